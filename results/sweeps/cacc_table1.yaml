# Reduced-budget CACC reproduction: the six learned methods of Table 1 / Figure 8, 3 seeds, 50k
# control steps with B = 8 env copies (5% of the paper's 1M steps; B = 8 instead of the paper's
# B = 1 for throughput), 50 held-out seeds. The same root as cacc_table1_1m.yaml, which extends
# its runs to 1M steps from their checkpoints; results/report.md shows the 1M runs.
root: runs/repro
scenarios: [cacc_catchup, cacc_slowdown]
algos: [ia2c, neurcomm, commnet, dial, imagcomm, neurcomm_2hop]
seeds: [0, 1, 2]
steps: 50000
overrides: {num_envs: 8}
eval_episodes: 50
workers: 2
