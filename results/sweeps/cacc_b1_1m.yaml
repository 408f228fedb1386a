# The paper's own batch: B = 1 env copy, 1M control steps (16,667 updates of T = 60), every
# learned method on both CACC scenarios, compiled, test episodes off, 50 held-out evaluation
# seeds (results/b1_1m/). A diagnostic beside Table 1 (which trains at B = 8): one or two seeds
# per method rank nothing. The file lists seed 0; results/b1_1m/ also holds seed 1
# (`--seeds 1`). `--scenarios` and `--algos` run a part of it; finished runs are skipped.
root: runs/b1
scenarios: [cacc_catchup, cacc_slowdown]
algos: [ia2c, neurcomm, commnet, dial, imagcomm, neurcomm_2hop]
seeds: [0]
steps: 1000000
overrides: {num_envs: 1, log_test_episodes: false, compile: true}
eval_episodes: 50
workers: 2
