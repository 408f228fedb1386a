# NeurComm on ATSC Monaco with the learner and configuration of the reference code's TensorFlow
# master, which made its published SUMO 1.2 curves (results/atsc_1m/README.md): the spatial
# discount alpha = 0.9, TensorFlow 1's RMSprop (accumulator from 1, eps inside the square root),
# the orthogonal initial scale sqrt(2) and the value term halved once more (value_coef 0.25;
# docs/algorithms.md, item 11). Otherwise as atsc_1m.yaml: 1M control steps, B = 1, compiled,
# 50 held-out evaluation seeds. Its twins: atsc_monaco_spatial_tf1_rmsprop.yaml (the optimiser
# alone) and atsc_monaco_spatial.yaml (PyTorch's learner).
root: runs/atsc_monaco_tf_master
scenarios: [atsc_monaco]
algos: [neurcomm]
seeds: [0]
steps: 1000000
overrides: {compile: true, a2c.coop_gamma: 0.9, a2c.rms_style: tf1, model.init_gain: 1.41421356,
            a2c.value_coef: 0.25}
eval_episodes: 50
workers: 1
