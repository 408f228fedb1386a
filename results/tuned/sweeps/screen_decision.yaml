# Screening, lever 6: the decision interval k (1 = every 0.1 s control step, as the paper; 5; 20).
root: runs/screen
scenarios: [cacc_catchup, cacc_slowdown]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
algos: [neurcomm, imagcomm]
grid: {decision_interval: [1, 5, 20]}
