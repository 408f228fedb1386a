# netmarl's recipe: the paper preset with the departures below, the same for every method. What
# each buys is measured in results/tuned/ (the table of effects, results/tuned/effects.md).
defaults:
  num_envs: 8                 # B = 8 env copies per batch
  decision_interval: 5        # decide every 0.5 s, hold the action for 5 control steps of 0.1 s
  learner: ppo                # the PPO update rule (netmarl.learners.ppo), with:
  update:
    advantage_norm: true      # advantages standardised per agent: the action signal is O(1)
    epochs: 4                 # PPO-style update: 4 passes over each batch ...
    minibatches: 2            # ... in 2 minibatches of 4 env copies ...
    clip_ratio: 0.2           # ... with the clipped surrogate
    gae_lambda: 0.95          # GAE(0.95) advantages instead of the n-step returns
  a2c:
    batch_size: 12            # T_B = 12 decisions = 60 control steps, the paper's batch in time
    entropy_coef: 0.01
    entropy_decay: linear     # the entropy bonus falls to 0 over the run: the policy sharpens
