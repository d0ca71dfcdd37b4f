description: >
  The tuning budget of paper Figure 1's push-and-reach grid, as pointmass_fig1_tuning:
  the same four settings per method, one seed, 100k env steps (a fifth of sawyer_fig1's
  budget: its 500k would take about 20 hours of runs here), evaluated once at the end on
  the test task with 50 episodes. TDM and TD3 + HER: reward scale {1, 10} x learning rate
  {1e-3, 3e-4}; MPC: planning horizon {15, 30} x the dynamics' learning rate {1e-3, 3e-4}.
  Batch 128 as in sawyer_fig1.
envs: [ptp/SawyerPushAndReach-v0]
seeds: [0]
budget: 100000
eval_steps: [100000]
episodes: 50
planner:
  name: paper
  n_segments: 4
  segment_steps: 25
learners:
  tdm_scale1_lr1e-3:
    method: tdm
    evaluations: &tdm_evaluations [mf_tdm_short, planning_tdm]
    hyperparams: {batch_size: 128, buffer_size: 100000, reward_scale: 1.0, learning_rate: 1.0e-3}
  tdm_scale10_lr1e-3:
    method: tdm
    evaluations: *tdm_evaluations
    hyperparams: {batch_size: 128, buffer_size: 100000, reward_scale: 10.0, learning_rate: 1.0e-3}
  tdm_scale1_lr3e-4:
    method: tdm
    evaluations: *tdm_evaluations
    hyperparams: {batch_size: 128, buffer_size: 100000, reward_scale: 1.0, learning_rate: 3.0e-4}
  tdm_scale10_lr3e-4:
    method: tdm
    evaluations: *tdm_evaluations
    hyperparams: {batch_size: 128, buffer_size: 100000, reward_scale: 10.0, learning_rate: 3.0e-4}
  td3_her_scale1_lr1e-3:
    method: td3_her
    evaluations: &her_evaluations [td3_her, planning_td3_her]
    hyperparams: {batch_size: 128, buffer_size: 100000, reward_scale: 1.0, learning_rate: 1.0e-3}
  td3_her_scale10_lr1e-3:
    method: td3_her
    evaluations: *her_evaluations
    hyperparams: {batch_size: 128, buffer_size: 100000, reward_scale: 10.0, learning_rate: 1.0e-3}
  td3_her_scale1_lr3e-4:
    method: td3_her
    evaluations: *her_evaluations
    hyperparams: {batch_size: 128, buffer_size: 100000, reward_scale: 1.0, learning_rate: 3.0e-4}
  td3_her_scale10_lr3e-4:
    method: td3_her
    evaluations: *her_evaluations
    hyperparams: {batch_size: 128, buffer_size: 100000, reward_scale: 10.0, learning_rate: 3.0e-4}
  mpc_h15_lr1e-3:
    method: mpc
    evaluations: [mpc]
    hyperparams: {horizon: 15, learning_rate: 1.0e-3}
  mpc_h30_lr1e-3:
    method: mpc
    evaluations: [mpc]
    hyperparams: {horizon: 30, learning_rate: 1.0e-3}
  mpc_h15_lr3e-4:
    method: mpc
    evaluations: [mpc]
    hyperparams: {horizon: 15, learning_rate: 3.0e-4}
  mpc_h30_lr3e-4:
    method: mpc
    evaluations: [mpc]
    hyperparams: {horizon: 30, learning_rate: 3.0e-4}
