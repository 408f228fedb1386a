# Lever 5, ImagComm's target: the next abstract state, from the online weights without gradient (EMA 0) or a slowly moving copy (EMA 0.99).
root: runs/tuned_effects
scenarios: [cacc_catchup, cacc_slowdown]
algos: [imagcomm]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 2
grid: {protocol.target: [abstract], protocol.target_ema: [0.0, 0.99]}
