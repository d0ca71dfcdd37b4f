description: A tiny grid for the tests (tiny networks, a few hundred env steps).
envs: [ptp/PointmassUWall-v0]
seeds: [0]
budget: 300
eval_steps: [150, 300]
episodes: 2
planner:
  name: paper
  n_segments: 4
  segment_steps: 25
  cem_kwargs: {population_size: 32, n_iterations: 2}
learners:
  tdm:
    method: tdm
    evaluations: [mf_tdm_short, planning_tdm_valid]
    hyperparams: &tiny
      buffer_size: 1000
      learning_starts: 100
      batch_size: 32
      policy_kwargs:
        net_arch: [16, 16]
  td3_her:
    method: td3_her
    evaluations: [td3_her]
    hyperparams: *tiny
  mpc:
    method: mpc
    evaluations: [mpc]
    hyperparams:
      n_models: 2
      net_arch: [16]
      epochs: 2
      n_sequences: 32
      horizon: 5
