# Random-shooting MPC on a learned dynamics ensemble
# (sb3_ptp.experiments.mpc_learner.MPCLearner): the ensemble, its fit (refit on every
# random-action transition collected so far at each evaluation point) and the planner.
default:
  n_models: 5
  net_arch: [200, 200]
  epochs: 50
  batch_size: 256
  learning_rate: 1.0e-3
  horizon: 15
  n_sequences: 1000
  propagation: sampled  # each member rolls out its share of the sequences (PETS)
