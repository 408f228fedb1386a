# netmarl's recipe: the paper preset with the departures below.
defaults:
  num_envs: 8                 # B = 8 env copies per batch
  decision_interval: 10       # one decision per second, held for 10 control steps of 0.1 s
  a2c:
    advantage_norm: true      # advantages standardised per agent and batch
    entropy_coef: 0.01
