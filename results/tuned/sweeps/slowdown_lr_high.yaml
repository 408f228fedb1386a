# Slow-down stability study: twice the learning rate (1e-3, constant). ImagComm, 500k control
# steps, 3 seeds.
root: runs/tuned_slowdown
scenarios: [cacc_slowdown]
algos: [imagcomm]
seeds: [0, 1, 2]
steps: 500000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
grid: {a2c.lr: [0.001]}
