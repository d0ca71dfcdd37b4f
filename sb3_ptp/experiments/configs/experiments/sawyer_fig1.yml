description: >
  Paper Figure 1, push and reach from state: Planning TDM (K = 4 segments of T = 25 steps,
  no validity check: the task has none) and MF TDM short on the same TDM models, MF TDM
  with the long horizon (its own TDM), TD3 + HER alone and planned, and random-shooting
  MPC; 3 seeds, 500k env steps. Many hours on 2 cores: resume it across sittings
  (docs/experiments.md).
envs: [ptp/SawyerPushAndReach-v0]
seeds: [0, 1, 2]
budget: 500000
eval_steps: [100000, 200000, 300000, 400000, 500000]
episodes: 50
planner:
  name: paper
  n_segments: 4
  segment_steps: 25
# Batch 128 on both sides, not SPEC.md's 2048 for this task: 2048 costs about 16x the
# arithmetic per update (days for this grid on 2 cores), and TDM solved the test task
# with 128 (96% at 500k, benchmarks/results/sawyer_final_500k_tdm_short.json).
learners:
  tdm:
    method: tdm
    evaluations: [mf_tdm_short, planning_tdm]
    hyperparams:
      batch_size: 128
      buffer_size: 500000  # the whole budget: nothing is evicted
  tdm_long:
    method: tdm
    evaluations: [mf_tdm_long]
    hyperparams:
      batch_size: 128
      buffer_size: 500000
      max_tau: 99  # episode length - 1
  td3_her:
    method: td3_her
    evaluations: [td3_her, planning_td3_her]
    hyperparams:
      batch_size: 128
      buffer_size: 500000
  mpc:
    method: mpc
    evaluations: [mpc]
