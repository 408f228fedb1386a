# The paper's own batch: B = 1 env copy, 1M control steps (16,667 updates of T = 60), seed 0,
# every learned method, compiled, test episodes off, 50 held-out evaluation seeds. A diagnostic
# beside Table 1 (which trains at B = 8): one seed per method ranks nothing. As committed all of
# Catch-up ran (`--scenarios cacc_catchup`; NeurComm and ImagComm in the fifth session, the other
# four in the sixth) and on Slow-down only `--algos imagcomm,neurcomm`; the other four Slow-down
# points are left for a longer session.
root: runs/b1
scenarios: [cacc_catchup, cacc_slowdown]
algos: [ia2c, neurcomm, commnet, dial, imagcomm, neurcomm_2hop]
seeds: [0]
steps: 1000000
overrides: {num_envs: 1, log_test_episodes: false, compile: true}
eval_episodes: 50
workers: 2
