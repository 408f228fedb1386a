# Screening, lever 1: the entropy coefficient (the base's 0.01 against the paper's 0.05, 0.002 and 0).
root: runs/screen
scenarios: [cacc_catchup, cacc_slowdown]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
algos: [neurcomm, imagcomm]
grid: {a2c.entropy_coef: [0.05, 0.002, 0.0]}
