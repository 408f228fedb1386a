# The paper's own batch: B = 1 env copy, 1M control steps (16,667 updates of T = 60), seed 0,
# every learned method, compiled, test episodes off, 50 held-out evaluation seeds. A diagnostic
# beside Table 1 (which trains at B = 8): one or two seeds per method rank nothing. As committed
# every point ran, in parts: NeurComm and ImagComm on both scenarios in the fifth and sixth
# sessions, the other four on Catch-up in the sixth and on Slow-down in the seventh
# (`--scenarios cacc_slowdown`; finished runs are skipped); seed 1 on Catch-up in the seventh
# (`--scenarios cacc_catchup --seeds 1`) and on Slow-down in the eighth (`--scenarios
# cacc_slowdown --seeds 1`).
root: runs/b1
scenarios: [cacc_catchup, cacc_slowdown]
algos: [ia2c, neurcomm, commnet, dial, imagcomm, neurcomm_2hop]
seeds: [0]
steps: 1000000
overrides: {num_envs: 1, log_test_episodes: false, compile: true}
eval_episodes: 50
workers: 2
