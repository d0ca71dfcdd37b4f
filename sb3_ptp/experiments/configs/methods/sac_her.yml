# SAC + HER (sb3_ptp.common.baselines.make_sac_her): SAC's constructor arguments, the
# same settings as TD3 + HER (SAC explores through its entropy term).
default:
  learning_rate: 1.0e-3
  batch_size: 128
  buffer_size: 1000000
  learning_starts: 1000
  gamma: 0.99
  train_freq: 1
  gradient_steps: -1
  replay_buffer_kwargs:
    n_sampled_goal: 4
    goal_selection_strategy: future
  policy_kwargs:
    net_arch: [400, 300]
ptp/SawyerPushAndReach-v0:
  batch_size: 2048
