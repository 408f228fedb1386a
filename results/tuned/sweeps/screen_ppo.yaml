# Screening, lever 2: the PPO-style update (4 epochs, 2 minibatches of 4 copies, clip 0.2, GAE 0.95).
root: runs/screen
scenarios: [cacc_catchup, cacc_slowdown]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
algos: [neurcomm, imagcomm]
grid: {a2c.epochs: [4], a2c.minibatches: [2], a2c.clip_ratio: [0.2], a2c.gae_lambda: [0.95]}
