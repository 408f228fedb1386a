# ATSC end-to-end demonstration run in the founding session: NeurComm and ImagComm on the Grid,
# 1 seed, 20k control steps with B = 2 SUMO copies (2 % of the paper's 1M), 3 evaluation episodes.
# Far too short to learn; it fills Table 2 / Figure 5 with measured numbers and exercises the path.
root: runs/repro
scenarios: [atsc_grid]
algos: [neurcomm, imagcomm]
seeds: [0]
steps: 20000
overrides: {num_envs: 2}
eval_episodes: 3
workers: 2
