# Screening, lever 4: the batch, T_B (decisions per update; 60 = one episode per copy) and B.
root: runs/screen
scenarios: [cacc_catchup, cacc_slowdown]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
algos: [neurcomm, imagcomm]
grid: {a2c.batch_size: [20]}
