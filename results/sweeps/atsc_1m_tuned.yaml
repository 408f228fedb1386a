# ATSC with the tuned preset (the CACC recipe's update rule): one ImagComm run per network,
# 1M control steps, B = 1, compiled, 50 held-out evaluation seeds, its own root so that it is
# never mixed with the paper-preset runs of atsc_1m.yaml.
root: runs/atsc_1m_tuned
scenarios: [atsc_grid, atsc_monaco]
algos: [imagcomm]
seeds: [0]
steps: 1000000
preset: tuned
overrides: {compile: true}
eval_episodes: 50
workers: 1
