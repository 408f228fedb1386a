# Slow-down stability study: twice the env copies (B = 16, in 4 minibatches of 4 copies, so each
# gradient step sees as many samples as the recipe's), the same number of control steps: half the
# updates, each averaging twice the episodes. ImagComm, 500k control steps, 2 seeds.
root: runs/tuned_slowdown
scenarios: [cacc_slowdown]
algos: [imagcomm]
seeds: [0, 1]
steps: 500000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
grid: {num_envs: [16], update.minibatches: [4]}
