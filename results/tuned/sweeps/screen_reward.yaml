# Screening, lever 3: reward scale (reward_norm 5000 -> 50000: the held decision's reward is a sum of 10) and the discount per decision.
root: runs/screen
scenarios: [cacc_catchup, cacc_slowdown]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
algos: [neurcomm, imagcomm]
grid: {a2c.reward_norm: [50000.0]}
