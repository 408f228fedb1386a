# The tuned recipe's table: every learned method on both CACC scenarios, 1M control steps per
# run (the paper's budget), 5 training seeds, evaluated once on the 50 held-out seeds
# 2000..2490 (greedy, and sampled with torch seed 0 beside it). `netmarl sweep` on this file
# trains and evaluates whatever is missing; `--seeds 0,1,2` then `--seeds 3,4` runs it in two
# parts.
root: runs/tuned
scenarios: [cacc_catchup, cacc_slowdown]
algos: [ia2c, neurcomm, commnet, dial, imagcomm, neurcomm_2hop]
seeds: [0, 1, 2, 3, 4]
steps: 1000000
preset: tuned
eval_episodes: 50
workers: 2
