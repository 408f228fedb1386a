# NeurComm on ATSC Monaco with the reference master configuration's spatial discount alpha = 0.9
# and TensorFlow 1's RMSprop (a2c.rms_style: tf1: the accumulator starts at 1, eps inside the
# square root), the optimiser of the reference code's TensorFlow master, which made its
# published SUMO 1.2 curves (results/atsc_1m/README.md); the rest of the learner is PyTorch's.
# Otherwise as atsc_1m.yaml: 1M control steps, B = 1, compiled, 50 held-out evaluation seeds.
# Its twins: atsc_monaco_spatial.yaml (PyTorch's optimiser) and atsc_monaco_tf_master.yaml
# (the whole TensorFlow master learner).
root: runs/atsc_monaco_spatial_tf1_rmsprop
scenarios: [atsc_monaco]
algos: [neurcomm]
seeds: [0]
steps: 1000000
overrides: {compile: true, a2c.coop_gamma: 0.9, a2c.rms_style: tf1}
eval_episodes: 50
workers: 1
