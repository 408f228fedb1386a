# Slow-down stability study, the base: the five ImagComm table runs (tuned preset, 500k control
# steps) evaluated on the validation episodes. Copy runs/tuned/cacc_slowdown/imagcomm/seed* into
# runs/tuned_slowdown/cacc_slowdown/imagcomm/ (without eval/) to evaluate them instead of training.
root: runs/tuned_slowdown
scenarios: [cacc_slowdown]
algos: [imagcomm]
seeds: [0, 1, 2, 3, 4]
steps: 500000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
