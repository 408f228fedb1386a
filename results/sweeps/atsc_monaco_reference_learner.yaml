# NeurComm on ATSC Monaco with the reference PyTorch branch's learner reproduced, the paper
# presets otherwise as atsc_1m.yaml (global reward, 1M control steps, B = 1, compiled):
# two bias vectors per LSTM cell (model.lstm_biases: 2), the rollout value from a second LSTM
# step (a2c.rollout_value: second_step, quirk Q1) and the double step at batch boundaries
# (a2c.batch_boundary: double_step, quirk Q2); docs/algorithms.md, "Reference quirks".
# Compared with the reference code's own training on the same machine in
# results/atsc_1m/README.md ("Reference learner").
root: runs/atsc_monaco_reference_learner
scenarios: [atsc_monaco]
algos: [neurcomm]
seeds: [0, 1]
steps: 1000000
overrides:
  compile: true
  model.lstm_biases: 2
  a2c.rollout_value: second_step
  a2c.batch_boundary: double_step
eval_episodes: 50
workers: 1
