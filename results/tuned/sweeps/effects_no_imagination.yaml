# ImagComm without the imagination loss (alpha = 0): its messages are then trained by the RL loss alone.
root: runs/tuned_effects
scenarios: [cacc_catchup, cacc_slowdown]
algos: [imagcomm]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 2
grid: {protocol.imag_weight: [0.0]}
