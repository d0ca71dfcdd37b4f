description: >
  The tuning budget of pointmass_fig2_latent_reward (paper Figure 2, latent reward, Eq. 4):
  TDM and TD3 + HER with pointmass_fig1_tuning's four settings, reward scale {1, 10} x
  learning rate {1e-3, 3e-4}, seed 0, the grid's 100k env steps, on the grid's VAE. The
  grid's own setting (scale 1, lr 1e-3) is its seed-0 run, so the three others run here.
  TDM is evaluated alone and by the planners that solve the true-state reward's task.
envs: [ptp/PointmassUWall-Image-v0]
seeds: [0]
budget: 100000
eval_steps: [50000, 100000]
episodes: 20
planner:
  name: paper
  n_segments: 4
  segment_steps: 25
  cem_kwargs: {population_size: 200, n_iterations: 8}
vae:
  samples: 50000
  epochs: 10
  dynamics_weight: 1.0
  reward: latent
learners:
  tdm_scale10_lr1e-3:
    method: tdm
    evaluations: &tdm_evaluations [mf_tdm_short, ptp, graph_latent_calibrated, ptp_graph]
    hyperparams: {buffer_size: 100000, reward_scale: 10.0, learning_rate: 1.0e-3}
  tdm_scale1_lr3e-4:
    method: tdm
    evaluations: *tdm_evaluations
    hyperparams: {buffer_size: 100000, reward_scale: 1.0, learning_rate: 3.0e-4}
  tdm_scale10_lr3e-4:
    method: tdm
    evaluations: *tdm_evaluations
    hyperparams: {buffer_size: 100000, reward_scale: 10.0, learning_rate: 3.0e-4}
  td3_her_scale10_lr1e-3:
    method: td3_her
    evaluations: &her_evaluations [td3_her, ptp]
    hyperparams: {buffer_size: 100000, reward_scale: 10.0, learning_rate: 1.0e-3}
  td3_her_scale1_lr3e-4:
    method: td3_her
    evaluations: *her_evaluations
    hyperparams: {buffer_size: 100000, reward_scale: 1.0, learning_rate: 3.0e-4}
  td3_her_scale10_lr3e-4:
    method: td3_her
    evaluations: *her_evaluations
    hyperparams: {buffer_size: 100000, reward_scale: 10.0, learning_rate: 3.0e-4}
