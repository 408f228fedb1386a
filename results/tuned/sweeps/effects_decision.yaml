# Lever 6, the decision interval: every 0.1 s control step (k = 1, T_B = 60) and every 1 s (k = 10, T_B = 6); the batch keeps 60 control steps.
root: runs/tuned_effects
scenarios: [cacc_catchup, cacc_slowdown]
algos: [imagcomm]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 2
grid: {decision_interval: [1], a2c.batch_size: [60]}
