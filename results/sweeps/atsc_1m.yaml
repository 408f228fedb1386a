# ATSC at the paper's budget: ImagComm and NeurComm on the Grid and on Monaco, 1M control steps
# each (1,000,080: 1,389 episodes of 720 steps, 8,334 updates of T_B = 120), the paper presets,
# B = 1, compiled, 50 held-out evaluation seeds. SUMO bounds a run at about 5 hours on one core,
# so the sweep runs one point at a time and leaves the second core to other work; an interrupted
# run resumes from its newest checkpoint (written at episode ends) on the next `netmarl sweep`.
root: runs/atsc_1m
scenarios: [atsc_grid, atsc_monaco]
algos: [imagcomm, neurcomm]
seeds: [0]
steps: 1000000
overrides: {compile: true}
eval_episodes: 50
workers: 1
