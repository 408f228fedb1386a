# CACC Table 1 at the paper's budget (results/report.md): the six learned methods, 1M control
# steps, seeds 0, 1, 2, B = 8 env copies (the paper steps one copy), 50 held-out evaluation
# seeds. In the committed results seeds 0 and 1 are 50k-step runs of cacc_table1.yaml (same
# root) extended from their checkpoints; seed 2 was trained from scratch.
# The greedy test episode after every training episode (the reference's CACC curve) is off from
# 50k steps on: at B = 8 it cost about four times the training itself. Learning curves of these
# runs use the training episodes.
root: runs/repro
scenarios: [cacc_catchup, cacc_slowdown]
algos: [ia2c, neurcomm, commnet, dial, imagcomm, neurcomm_2hop]
seeds: [0, 1, 2]
steps: 1000000
overrides: {num_envs: 8, log_test_episodes: false}
eval_episodes: 50
workers: 2
