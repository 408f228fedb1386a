# ATSC Table 1 / Table 2 study: the five paper methods on the Grid and on Monaco, 1 seed, 100k
# control steps (10 % of the paper's 1M; about 139 episodes of 720 steps), the presets' B = 1.
# SUMO dominates the cost here (about 40-60 training steps/s per core once the network fills),
# so one run takes 30-45 minutes on one core. Evaluation uses 10 of the 50 held-out seeds
# (2000, 2010, ..., 2090): 50 SUMO episodes would take longer than the training budget allows.
root: runs/repro
scenarios: [atsc_grid, atsc_monaco]
algos: [ia2c, neurcomm, commnet, dial, imagcomm]
seeds: [0]
steps: 100000
eval_episodes: 10
workers: 2
