# CACC Slow-down presets: the reference configs config_*_slowdown.ini and, for ImagComm, the
# NeurComm config plus alpha = 1 (docs/algorithms.md, "Paper presets").
defaults:
  total_steps: 1000000        # 1M control steps per run (paper, sec. 5.2)
  num_envs: 1                 # B = 1: the paper-faithful setting
  log_test_episodes: true     # reference CACC curve: a greedy test episode after each training one
  a2c:
    batch_size: 60            # T_B (n-step length); 10 updates per 600-step episode
    gamma: 0.99
    lr: 0.0005                # RMSprop, constant (lr_decay constant in every reference config)
    rms_alpha: 0.99
    rms_eps: 0.00001
    max_grad_norm: 40.0       # joint L2 clip over all agents
    value_coef: 0.5           # critic lr 2.5e-4 = 5e-4 x 0.5 (docs/algorithms.md, "Paper presets")
    entropy_coef: 0.05
  model:
    hidden: 64                # width of every layer and of the LSTM
algos:
  ia2c:     {a2c: {reward_norm: 800, coop_gamma: 0.8}}
  ia2c_fp:  {a2c: {reward_norm: 800, coop_gamma: 0.9}}
  ia2c_cu:  {a2c: {reward_norm: 800, coop_gamma: 0.8}}
  neurcomm: {a2c: {reward_norm: 5000, coop_gamma: -1}}
  commnet:  {a2c: {reward_norm: 5000, coop_gamma: -1}}
  dial:     {a2c: {reward_norm: 5000, coop_gamma: -1}}
  imagcomm: {a2c: {reward_norm: 5000, coop_gamma: -1}, protocol: {imag_weight: 1.0}}
  neurcomm_2hop: {a2c: {reward_norm: 5000, coop_gamma: -1}}
