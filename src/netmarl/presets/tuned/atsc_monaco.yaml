# netmarl's recipe carried over from CACC to traffic signals: the update-rule departures only
# (SUMO already decides every 5 s, and one SUMO copy is the paper's B). Measured on this
# scenario to 148k of the 1M steps of results/sweeps/atsc_1m_tuned.yaml (ImagComm): no nearer
# `greedy` than the paper presets' runs there (results/atsc_1m/README.md).
defaults:
  learner: ppo                # the PPO update rule (netmarl.learners.ppo), with:
  update:
    advantage_norm: true      # advantages standardised per agent and batch
    epochs: 4                 # PPO-style update: 4 passes over each 120-step batch ...
    clip_ratio: 0.2           # ... with the clipped surrogate
    gae_lambda: 0.95          # GAE(0.95) advantages instead of the n-step returns
  a2c:
    entropy_decay: linear     # the entropy bonus (0.01) falls to 0 over the run
