# TD3 + HER (sb3_ptp.common.baselines.make_td3_her): TD3's constructor arguments and
# `exploration_noise`, matched to TDM's networks, batch, learning rate and one update per
# env step; gamma < 1 since it has no horizon.
default:
  learning_rate: 1.0e-3
  batch_size: 128
  buffer_size: 1000000
  learning_starts: 1000
  gamma: 0.99
  train_freq: 1
  gradient_steps: -1
  exploration_noise: 0.1
  replay_buffer_kwargs:
    n_sampled_goal: 4
    goal_selection_strategy: future
  policy_kwargs:
    net_arch: [400, 300]
ptp/SawyerPushAndReach-v0:
  batch_size: 2048
