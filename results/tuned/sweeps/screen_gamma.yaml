# Screening, lever 3: the discount per decision (0.99 per 1 s decision is 0.999 per control step; 0.9 per decision is about the paper's 0.99 per control step).
root: runs/screen
scenarios: [cacc_catchup, cacc_slowdown]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
algos: [neurcomm, imagcomm]
grid: {a2c.gamma: [0.9]}
