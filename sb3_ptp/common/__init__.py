"""Pieces shared by the sb3_ptp algorithms: goal-env checks, TDM reward, evaluation, baselines."""

from sb3_ptp.common.baselines import TD3_HER_DEFAULTS, make_sac_her, make_td3_her
from sb3_ptp.common.evaluation import TAU_MODES, evaluate_goal_policy, horizon_for_step
from sb3_ptp.common.goal_env import check_goal_env, tdm_reward

__all__ = [
    "TAU_MODES",
    "TD3_HER_DEFAULTS",
    "check_goal_env",
    "evaluate_goal_policy",
    "horizon_for_step",
    "make_sac_her",
    "make_td3_her",
    "tdm_reward",
]
