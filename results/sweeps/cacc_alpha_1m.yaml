# The imagination-weight study (Figure 4) at the paper's budget: ImagComm, the paper's five
# alphas, 1 seed, 1M control steps, B = 8, in its own root (results/alpha_1m/). It extends the
# 50k runs of cacc_alpha.yaml (same root) from their checkpoints; results/alpha_50k/ keeps their
# report. As in cacc_table1_1m.yaml, the greedy test episode after every training episode is off
# from 50k steps on; learning curves use the training episodes.
root: runs/alpha
scenarios: [cacc_catchup, cacc_slowdown]
algos: [imagcomm]
seeds: [0]
steps: 1000000
overrides: {num_envs: 8, log_test_episodes: false}
grid: {protocol.imag_weight: [0.01, 0.1, 1, 10, 100]}
eval_episodes: 50
workers: 2
