# ATSC Monaco presets: the reference configs config_*_net.ini, PyTorch branch (NeurComm
# coop_gamma -1 there, 0.9 on the TF master) and, for ImagComm, the NeurComm config plus
# alpha = 0.1 (paper sec. 5.3; docs/algorithms.md, "Paper presets").
defaults:
  total_steps: 1000000        # 1M control steps: about 1389 episodes of 720 steps
  num_envs: 1
  log_test_episodes: false    # logs the training episode (docs/algorithms.md, "Learning curves")
  a2c:
    batch_size: 120           # T_B; 6 updates per 720-step episode
    gamma: 0.99
    lr: 0.0005
    rms_alpha: 0.99
    rms_eps: 0.00001
    max_grad_norm: 40.0
    value_coef: 0.5
    entropy_coef: 0.01
  model:
    hidden: 64                # width of every layer and of the LSTM
algos:
  ia2c:     {a2c: {reward_norm: 100, coop_gamma: 0.9}}
  ia2c_fp:  {a2c: {reward_norm: 100, coop_gamma: 0.9}}
  ia2c_cu:  {a2c: {reward_norm: 100, coop_gamma: 0.9}}
  neurcomm: {a2c: {reward_norm: 2000, coop_gamma: -1}}
  commnet:  {a2c: {reward_norm: 2000, coop_gamma: 0.9}}
  dial:     {a2c: {reward_norm: 2000, coop_gamma: 0.9}}
  imagcomm: {a2c: {reward_norm: 2000, coop_gamma: -1}, protocol: {imag_weight: 0.1}}
  neurcomm_2hop: {a2c: {reward_norm: 2000, coop_gamma: -1}}   # beyond the paper (CACC only there)
