# Screening, lever 3: advantage normalisation off (the base has it on).
root: runs/screen
scenarios: [cacc_catchup, cacc_slowdown]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
algos: [neurcomm, imagcomm]
grid: {a2c.advantage_norm: [false]}
