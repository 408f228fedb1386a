# The tuned recipe's table: every learned method on both CACC scenarios, 500k control steps per
# run (half the paper's 1M budget), 5 training seeds, evaluated once on the 50 held-out seeds
# 2000..2490 (greedy, and sampled with torch seed 0 beside it). `netmarl sweep` on this file
# trains and evaluates whatever is missing; it may run in parts (`--seeds 0,1,2`,
# `--seeds 3,4 --algos imagcomm,neurcomm`, ...), which share the root.
root: runs/tuned
scenarios: [cacc_catchup, cacc_slowdown]
algos: [ia2c, neurcomm, commnet, dial, imagcomm, neurcomm_2hop]
seeds: [0, 1, 2, 3, 4]
steps: 500000
preset: tuned
eval_episodes: 50
workers: 2
