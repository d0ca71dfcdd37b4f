description: >
  A tiny image grid for the tests: a VAE of 200 image triples and 1 epoch, tiny networks,
  a few hundred env steps, every latent evaluation.
envs: [ptp/PointmassUWall-Image-v0]
seeds: [0]
budget: 300
eval_steps: [150, 300]
episodes: 2
planner:
  name: paper
  n_segments: 4
  segment_steps: 25
  cem_kwargs: {population_size: 32, n_iterations: 2}
vae:
  samples: 200
  epochs: 1
  dynamics_weight: 1.0
  reward: state
learners:
  tdm:
    method: tdm
    evaluations: [mf_tdm_short, ptp, planning_no_projection, graph_latent,
                  graph_latent_calibrated, ptp_graph, graph_start_no_projection]
    hyperparams: &tiny
      buffer_size: 1000
      learning_starts: 100
      batch_size: 32
      policy_kwargs:
        net_arch: [16, 16]
  td3_her:
    method: td3_her
    evaluations: [td3_her, ptp]
    hyperparams: *tiny
