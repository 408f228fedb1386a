# CACC Table 1 at the paper's budget: the six learned methods, 1M control steps, seeds 0 and 1
# (the founding session's 50k runs of these seeds are extended from their checkpoints), B = 8
# env copies (the paper steps one copy), 50 held-out evaluation seeds. Seed 2 stays at 50k: the
# 2-core machine fitted two seeds at 1M in the session that ran this.
# The greedy test episode after every training episode (the reference's CACC curve) is off from
# 50k steps on: at B = 8 it cost about four times the training itself. Learning curves of these
# runs use the training episodes.
root: runs/repro
scenarios: [cacc_catchup, cacc_slowdown]
algos: [ia2c, neurcomm, commnet, dial, imagcomm, neurcomm_2hop]
seeds: [0, 1]
steps: 1000000
overrides: {num_envs: 8, log_test_episodes: false}
eval_episodes: 50
workers: 2
