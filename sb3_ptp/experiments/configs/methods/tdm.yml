# TDM (sb3_ptp.TDM): constructor arguments by env id; `default` applies to every env and
# an env's entry updates it (one level deep). Values from /work/shared/SPEC.md
# ("TDM as the reference code trained it").
default:
  max_tau: 25
  learning_rate: 1.0e-3
  batch_size: 128
  buffer_size: 1000000
  learning_starts: 1000
  reward_scale: 1.0
  exploration_noise: 0.1
  policy_kwargs:
    net_arch: [400, 300]
ptp/SawyerPushAndReach-v0:
  batch_size: 2048
  reward_scale: 10.0
