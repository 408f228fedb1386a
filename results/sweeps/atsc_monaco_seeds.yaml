# NeurComm on ATSC Monaco with further training seeds (1, 2), the paper presets otherwise as
# atsc_1m.yaml (global reward, 1M control steps, B = 1, compiled, 50 held-out evaluation seeds):
# whether the seed-0 runs' missing early rise (results/atsc_1m/README.md) is the luck of one seed.
root: runs/atsc_monaco_seeds
scenarios: [atsc_monaco]
algos: [neurcomm]
seeds: [1, 2]
steps: 1000000
overrides: {compile: true}
eval_episodes: 50
workers: 1
