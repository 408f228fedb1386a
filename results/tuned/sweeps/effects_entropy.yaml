# Lever 1, entropy: a constant coefficient of 0.05 (the paper's), 0.01 and 0 instead of the decay from 0.01 to 0.
root: runs/tuned_effects
scenarios: [cacc_catchup, cacc_slowdown]
algos: [imagcomm]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 2
grid: {a2c.entropy_decay: [constant], a2c.entropy_coef: [0.05, 0.01, 0.0]}
