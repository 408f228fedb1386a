# Reduced-budget imagination-weight study (Figure 4) on CACC: ImagComm, the paper's five alphas,
# 1 seed, 50k steps, B = 8;
# alpha = 1 is the preset and shares its run with cacc_table1.yaml.
root: runs/repro
scenarios: [cacc_catchup, cacc_slowdown]
algos: [imagcomm]
seeds: [0]
steps: 50000
overrides: {num_envs: 8}
grid: {protocol.imag_weight: [0.01, 0.1, 1, 10, 100]}
eval_episodes: 50
workers: 2
