# Lever 5, ImagComm's target: the embedding standardised per agent and feature over the batch.
root: runs/tuned_effects
scenarios: [cacc_catchup, cacc_slowdown]
algos: [imagcomm]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 2
grid: {protocol.normalize_target: [true]}
