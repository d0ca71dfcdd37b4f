"""Sawyer push and reach: Planning TDM vs MF TDM vs TD3+HER on the test task (paper
Section 5.1), success at 0.06 m and final hand and puck distances against env steps.

Same machinery as ``pointmass_learning.py`` (``--save-dir`` and ``--resume`` to finish a
long run across sittings); TDM uses SPEC.md's reward scale 10 for this task. No oracle
exists here, so steps to success are reported, not compared. The HER learners (TD3,
SAC) can also be evaluated with the planner at its defaults (``cem``, ``graph``), which
needs them trained with ``--reward-type sparse``.

    .venv/bin/python benchmarks/sawyer_learning.py --steps 10000 20000 --seeds 0 \\
        --episodes 20
"""

from __future__ import annotations

from typing import Any

from pointmass_learning import Learner, Suite, main
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.common.baselines import make_sac_her, make_td3_her
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.planning import (
    Follower,
    GraphPlanner,
    PaperCEM,
    Planner,
    ScheduleFollower,
    StepCEM,
    TDMValue,
    ValueAdapter,
)

SHORT_TAU = 25
FINAL_INFO = ("hand_distance", "puck_distance", "is_success_0.08", "is_success_0.12")


def _evaluate(model: Any, env: VecEnv, n: int, seed: int, **kwargs: Any) -> dict:
    return evaluate_goal_policy(model, env, n, seed=seed, final_info_keys=FINAL_INFO, **kwargs)


def _default_planner(
    model: BaseAlgorithm, env: VecEnv, n: int, seed: int, planner: Planner
) -> dict:
    """The PlanningWrapper at its defaults around ``planner`` (a step planner: ``StepCEM``
    or ``GraphPlanner``)."""
    return _evaluate(PlanningWrapper(model, planner=planner, seed=seed), env, n, seed)


def _planned(
    model: BaseAlgorithm,
    env: VecEnv,
    n: int,
    seed: int,
    follower: Follower | None = None,
    value: ValueAdapter | None = None,
) -> dict:
    """Planning TDM: K = 4 segments of T = 25 steps (Eq. 3, the paper's schedule unless
    ``follower`` says otherwise)."""
    planner = PlanningWrapper(
        model,
        planner=PaperCEM(n_segments=4, segment_steps=SHORT_TAU),
        follower=follower,
        value=value,
        seed=seed,
    )
    return _evaluate(planner, env, n, seed)


SAWYER = Suite(
    train_id="ptp/SawyerPushAndReach-v0",
    test_id="ptp/SawyerPushAndReach-Test-v0",
    learners={
        "tdm_short": Learner(
            lambda env, seed: TDM(
                "MultiInputPolicy", env, max_tau=SHORT_TAU, reward_scale=10.0, seed=seed
            ),
            ("mf_tdm_short", "planning_tdm", "planning_tdm_adaptive"),
        ),
        "td3_her": Learner(
            lambda env, seed: make_td3_her(env, seed=seed), ("td3_her", "cem", "graph")
        ),
        "sac_her": Learner(
            lambda env, seed: make_sac_her(env, seed=seed), ("td3_her", "cem", "graph")
        ),
    },
    evaluations={
        "mf_tdm_short": lambda model, env, n, seed: _evaluate(
            model, env, n, seed, tau_mode="fixed", tau=SHORT_TAU
        ),
        "planning_tdm": _planned,
        # The policy told the steps it needs; a hand step of 0.02 m is worth 0.2 of
        # the value at reward scale 10, about the pointmass's 0.25, so the same tolerance.
        "planning_tdm_adaptive": lambda model, env, n, seed: _planned(
            model,
            env,
            n,
            seed,
            ScheduleFollower(segment_steps=SHORT_TAU, adaptive_horizon=True),
            TDMValue(model, tolerance=0.2, reach=1.0),
        ),
        "td3_her": lambda model, env, n, seed: _evaluate(model, env, n, seed),
        "cem": lambda model, env, n, seed: _default_planner(model, env, n, seed, StepCEM()),
        "graph": lambda model, env, n, seed: _default_planner(model, env, n, seed, GraphPlanner()),
    },
)

if __name__ == "__main__":
    main(SAWYER, "sawyer_learning.json", description=__doc__.splitlines()[0])
