# Reduced-budget imagination-weight study (Figure 4) on CACC: ImagComm, the paper's five alphas,
# 1 seed, 50k steps, B = 8, in its own root; results/alpha_50k/ is its report. The same root as
# cacc_alpha_1m.yaml, which extends these runs to 1M steps from their checkpoints. The alpha = 1
# point is the configuration of Table 1's ImagComm seed 0.
root: runs/alpha
scenarios: [cacc_catchup, cacc_slowdown]
algos: [imagcomm]
seeds: [0]
steps: 50000
overrides: {num_envs: 8}
grid: {protocol.imag_weight: [0.01, 0.1, 1, 10, 100]}
eval_episodes: 50
workers: 2
