# Reduced-budget imagination-weight study (Figure 4) on CACC: ImagComm, alpha in {0.1, 1, 10}
# (the paper also has 0.01 and 100; cut for machine time), 1 seed, 50k steps, B = 8;
# alpha = 1 is the preset and shares its run with cacc_table1.yaml.
root: runs/repro
scenarios: [cacc_catchup, cacc_slowdown]
algos: [imagcomm]
seeds: [0]
steps: 50000
overrides: {num_envs: 8}
grid: {protocol.imag_weight: [0.1, 1, 10]}
eval_episodes: 50
workers: 2
