description: >
  Paper Figure 1, pointmass from state: Planning TDM (with and without the validity
  check, the paper's "state penalty") and MF TDM short on the same TDM models, MF TDM
  with the long horizon (its own TDM), TD3 + HER alone and planned, and random-shooting
  MPC; 3 seeds. 53 minutes with --workers 2 on 2 idle cores (measured 2026-12-20,
  docs/results.md).
envs: [ptp/PointmassUWall-v0]
seeds: [0, 1, 2]
budget: 40000
eval_steps: [10000, 20000, 30000, 40000]
episodes: 20
# Planning TDM as SPEC.md gives it: K = 4 segments of T = 25 steps (Eq. 3).
planner:
  name: paper
  n_segments: 4
  segment_steps: 25
learners:
  tdm:
    method: tdm
    evaluations: [mf_tdm_short, mf_tdm_long, planning_tdm, planning_tdm_valid]
    hyperparams:
      buffer_size: 40000  # the whole budget: nothing is evicted, as with 1M
  # MF TDM with the paper's long horizon: its own TDM, max_tau = episode length - 1, told
  # the steps left (tdm/mf_tdm_long above is the 25-step TDM told min(steps left, 25))
  tdm_long:
    method: tdm
    evaluations: [mf_tdm_long]
    hyperparams:
      buffer_size: 40000
      max_tau: 99
  td3_her:
    method: td3_her
    evaluations: [td3_her, planning_td3_her_valid]
    hyperparams:
      buffer_size: 40000
  mpc:
    method: mpc
    evaluations: [mpc]
