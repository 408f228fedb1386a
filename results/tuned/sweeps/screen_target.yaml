# Screening, lever 5: ImagComm's imagination target (the paper's jointly trained embedding is the base).
root: runs/screen
scenarios: [cacc_catchup, cacc_slowdown]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
algos: [imagcomm]
grid: {protocol.detach_target: [true]}
