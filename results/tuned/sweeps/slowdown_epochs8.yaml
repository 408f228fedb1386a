# Slow-down stability study: 8 optimiser passes over each batch instead of 4. ImagComm, 500k
# control steps, 2 seeds.
root: runs/tuned_slowdown
scenarios: [cacc_slowdown]
algos: [imagcomm]
seeds: [0, 1]
steps: 500000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
grid: {update.epochs: [8]}
