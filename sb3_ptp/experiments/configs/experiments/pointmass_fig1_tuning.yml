description: >
  The tuning budget of paper Figure 1's pointmass grid: the same four settings per method
  (two values of two hyperparameters), one seed, the grid's 40k env steps, evaluated once
  at the end on the test task. TDM (short and long horizon) and TD3 + HER: reward scale
  {1, 10} x learning rate {1e-3, 3e-4}; MPC: planning horizon {15, 30} x the dynamics'
  learning rate {1e-3, 3e-4}. pointmass_fig1 runs each method with the setting that did
  best here (docs/results.md, "Tuning budget"; the tdm_long settings were added and run
  later, with the same outcome).
envs: [ptp/PointmassUWall-v0]
seeds: [0]
budget: 40000
eval_steps: [40000]
episodes: 20
planner:
  name: paper
  n_segments: 4
  segment_steps: 25
learners:
  tdm_scale1_lr1e-3:
    method: tdm
    evaluations: &tdm_evaluations [mf_tdm_short, planning_tdm_valid]
    hyperparams: {buffer_size: 40000, reward_scale: 1.0, learning_rate: 1.0e-3}
  tdm_scale10_lr1e-3:
    method: tdm
    evaluations: *tdm_evaluations
    hyperparams: {buffer_size: 40000, reward_scale: 10.0, learning_rate: 1.0e-3}
  tdm_scale1_lr3e-4:
    method: tdm
    evaluations: *tdm_evaluations
    hyperparams: {buffer_size: 40000, reward_scale: 1.0, learning_rate: 3.0e-4}
  tdm_scale10_lr3e-4:
    method: tdm
    evaluations: *tdm_evaluations
    hyperparams: {buffer_size: 40000, reward_scale: 10.0, learning_rate: 3.0e-4}
  tdm_long_scale1_lr1e-3:
    method: tdm
    evaluations: &tdm_long_evaluations [mf_tdm_long]
    hyperparams: {buffer_size: 40000, max_tau: 99, reward_scale: 1.0, learning_rate: 1.0e-3}
  tdm_long_scale10_lr1e-3:
    method: tdm
    evaluations: *tdm_long_evaluations
    hyperparams: {buffer_size: 40000, max_tau: 99, reward_scale: 10.0, learning_rate: 1.0e-3}
  tdm_long_scale1_lr3e-4:
    method: tdm
    evaluations: *tdm_long_evaluations
    hyperparams: {buffer_size: 40000, max_tau: 99, reward_scale: 1.0, learning_rate: 3.0e-4}
  tdm_long_scale10_lr3e-4:
    method: tdm
    evaluations: *tdm_long_evaluations
    hyperparams: {buffer_size: 40000, max_tau: 99, reward_scale: 10.0, learning_rate: 3.0e-4}
  td3_her_scale1_lr1e-3:
    method: td3_her
    evaluations: &her_evaluations [td3_her, planning_td3_her_valid]
    hyperparams: {buffer_size: 40000, reward_scale: 1.0, learning_rate: 1.0e-3}
  td3_her_scale10_lr1e-3:
    method: td3_her
    evaluations: *her_evaluations
    hyperparams: {buffer_size: 40000, reward_scale: 10.0, learning_rate: 1.0e-3}
  td3_her_scale1_lr3e-4:
    method: td3_her
    evaluations: *her_evaluations
    hyperparams: {buffer_size: 40000, reward_scale: 1.0, learning_rate: 3.0e-4}
  td3_her_scale10_lr3e-4:
    method: td3_her
    evaluations: *her_evaluations
    hyperparams: {buffer_size: 40000, reward_scale: 10.0, learning_rate: 3.0e-4}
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
