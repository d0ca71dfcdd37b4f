description: >
  Paper Figure 2, pointmass from images: TDM and TD3 + HER on the latents of one VAE per
  experiment (trained first, here, on 50k image triples with the linear dynamics term),
  rewarded with the true-state reward (Eq. 2). The TDM is evaluated as MF TDM, PTP,
  planning without projection, graph search over its buffer's latents (default and
  calibrated tolerances), and PTP started from the graph's path with and without
  projection; TD3 + HER alone and with PTP. 3 seeds; hours of CPU (docs/experiments.md,
  image experiments). pointmass_fig2_no_dynamics and pointmass_fig2_latent_reward are the
  same grid without Eq. 5 and with the latent reward (Eq. 4).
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
  dynamics_weight: 1.0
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
