# Reduced-budget imagination-weight study (Figure 4) on CACC: ImagComm, the paper's five alphas,
# 1 seed, 50k steps, B = 8, in its own root (results/alpha_50k/ was made from these runs; the
# founding session ran them inside runs/repro, sharing alpha = 1 with the Table 1 sweep, and
# they were copied to their own root before that sweep extended its runs to 1M steps).
root: runs/alpha
scenarios: [cacc_catchup, cacc_slowdown]
algos: [imagcomm]
seeds: [0]
steps: 50000
overrides: {num_envs: 8}
grid: {protocol.imag_weight: [0.01, 0.1, 1, 10, 100]}
eval_episodes: 50
workers: 2
