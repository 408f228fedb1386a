# NeurComm on ATSC Monaco with the spatial discount alpha = 0.9 (coop_gamma 0.9) instead of the
# paper presets' global reward (coop_gamma -1): the reference repository's master configuration
# for Monaco NeurComm, one of the two settings its published SUMO 1.2 curve may have used
# (results/atsc_1m/README.md). Otherwise as
# atsc_1m.yaml: 1M control steps, B = 1, compiled, 50 held-out evaluation seeds.
root: runs/atsc_monaco_spatial
scenarios: [atsc_monaco]
algos: [neurcomm]
seeds: [0]
steps: 1000000
overrides: {compile: true, a2c.coop_gamma: 0.9}
eval_episodes: 50
workers: 1
