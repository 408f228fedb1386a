# Screening, lever 5: ImagComm's self-predictive target, the next abstract state from a slowly moving copy (EMA 0.99) or the online weights without gradient (0).
root: runs/screen
scenarios: [cacc_catchup, cacc_slowdown]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
algos: [imagcomm]
grid: {protocol.target: [abstract], protocol.target_ema: [0.0, 0.99]}
