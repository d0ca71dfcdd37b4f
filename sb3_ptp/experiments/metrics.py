"""The metrics every method is scored by, defined once: from the per-episode results of
``sb3_ptp.common.evaluation.evaluate_goal_policy`` to one row of numbers."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from gym_ptp import geometry
from gym_ptp.envs.pointmass import PointmassUWallEnv

#: The columns :func:`summarize` fills, in the CSV's order.
METRICS = (
    "success_final",  # success at the episode's last step
    "success_any",  # success at any step of the episode
    "steps_to_success",  # first successful step, mean over the episodes with one
    "steps_over_oracle",  # that over the oracle's fewest steps, mean (None: no oracle)
    "final_distance",  # distance to the goal at the episode's end, mean
)


#: Steps after which the oracle gives up on a goal (the map's longest path takes < 100).
ORACLE_MAX_STEPS = 1000


def pointmass_oracle_steps(start: np.ndarray, goal: np.ndarray) -> int:
    """Steps the shortest-path oracle (``gym_ptp.geometry.oracle_action``) needs from
    ``start`` until the env reports success for ``goal`` (at least 1: a policy's first
    success is at its step 1 or later).

    :raises ValueError: if it does not get there in :data:`ORACLE_MAX_STEPS` steps
    """
    env = PointmassUWallEnv()
    obs, info = env.reset(options={"state": start, "goal": goal})
    steps = 0
    while not info["is_success"]:
        if steps == ORACLE_MAX_STEPS:
            raise ValueError(
                f"the oracle did not reach the goal {goal} from {start} in {steps} steps"
            )
        obs, _, _, _, info = env.step(geometry.oracle_action(obs["observation"], goal))
        steps += 1
    return max(steps, 1)


def steps_over_oracle(
    scores: dict[str, Any], oracle_steps: Callable[[np.ndarray, np.ndarray], int]
) -> float | None:
    """Mean over the successful episodes of steps to success / the oracle's fewest steps
    (None without a successful episode)."""
    ratios = [
        steps / oracle_steps(start, goal)
        for steps, start, goal in zip(
            scores["first_success_steps"], scores["starts"], scores["goals"]
        )
        if steps is not None
    ]
    return float(np.mean(ratios)) if ratios else None


def summarize(
    scores: dict[str, Any],
    distance_key: str,
    oracle_steps: Callable[[np.ndarray, np.ndarray], int] | None = None,
) -> dict[str, float | None]:
    """The :data:`METRICS` of one evaluation.

    :param scores: ``evaluate_goal_policy``'s result, run with
        ``final_info_keys=(distance_key,)``
    :param distance_key: the ``info`` entry holding the distance to the goal
    :param oracle_steps: fewest steps from a start to its goal, where an oracle exists
    """
    first = scores["first_success_steps"]
    reached = [step for step in first if step is not None]
    ratio = None if oracle_steps is None else steps_over_oracle(scores, oracle_steps)
    return {
        "success_final": scores["success_rate"],
        "success_any": len(reached) / len(first),
        "steps_to_success": scores["mean_steps_to_success"],
        "steps_over_oracle": ratio,
        "final_distance": scores[f"final_{distance_key}"],
    }
