# ATSC end-to-end demonstration: NeurComm and ImagComm on the Grid, 1 seed, 20k control steps
# with B = 2 SUMO copies (2 % of the paper's 1M), 3 evaluation episodes. Far too short to learn;
# it exercises the path. Its own root, not in results/report.md (the ATSC study there is
# atsc_table2.yaml).
root: runs/atsc_smoke_20k
scenarios: [atsc_grid]
algos: [neurcomm, imagcomm]
seeds: [0]
steps: 20000
overrides: {num_envs: 2}
eval_episodes: 3
workers: 2
