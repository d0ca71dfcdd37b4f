description: >
  pointmass_fig2 without the linear dynamics term: its VAE is trained with Eq. 5 weighted
  0 (as the authors' code ran it), everything else as in pointmass_fig2 (the paper's
  ablation "the linear dynamics term helps"). Hours of CPU (docs/experiments.md).
envs: [ptp/PointmassUWall-Image-v0]
seeds: [0, 1, 2]
budget: 100000
eval_steps: [25000, 50000, 75000, 100000]
episodes: 20
# The CEM planners as in pointmass_fig1 (Eq. 3, K = 4 segments of T = 25 steps; TD3 + HER's
# dense reward gives no step counts to plan by), with the CEM budget of
# benchmarks/ptp_learning.py's PTP: the value objective's default 1000 x 15 would project
# ~10x as many candidates. graph_latent plans by steps and ignores K and T.
planner:
  name: paper
  n_segments: 4
  segment_steps: 25
  cem_kwargs: {population_size: 200, n_iterations: 8}
vae:
  samples: 50000
  epochs: 10
  dynamics_weight: 0.0
  reward: state
learners:
  tdm:
    method: tdm
    evaluations: [mf_tdm_short, ptp, planning_no_projection, graph_latent,
                  graph_latent_calibrated, ptp_graph, graph_start_no_projection]
    hyperparams:
      buffer_size: 100000  # the whole budget: nothing is evicted
  td3_her:
    method: td3_her
    evaluations: [td3_her, ptp]
    hyperparams:
      buffer_size: 100000
