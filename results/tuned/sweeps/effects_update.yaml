# Lever 2, the update rule: A2C as the paper (one pass, no clipping, n-step returns) instead of the PPO-style update.
root: runs/tuned_effects
scenarios: [cacc_catchup, cacc_slowdown]
algos: [imagcomm]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 2
grid: {update.epochs: [1], update.minibatches: [1], update.clip_ratio: [0.0], update.gae_lambda: [1.0]}
