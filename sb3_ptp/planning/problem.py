"""The planning problem every planner shares: the value (``V(s, g, T)`` and the policy's
step counts), the sub-goal space and the episode length, with the checks and timing of
every value call."""

from __future__ import annotations

import time

import numpy as np

from sb3_ptp.planning.failures import Failures
from sb3_ptp.planning.objective import plan_steps
from sb3_ptp.planning.space import SubgoalSpace
from sb3_ptp.planning.values import ValueAdapter

#: steps standing for "never": finite, so that plans that never reach still rank
UNREACHABLE_STEPS = 1e6
#: how much more a step beyond ``max_segment_steps`` costs than one within it: the value
#: cannot vouch for those, so chains of segments it can judge win
UNVOUCHED_FACTOR = 10.0
#: the longest segment trusted to a value without a horizon (HER): half the paper's T, since
#: their actors miss turns that their critics count about right (tuning set,
#: docs/planning.md)
SEGMENT_STEPS_WITHOUT_HORIZON = 12


class PlanningProblem:
    """What a planner plans over, from one env's unbatched Dict observation.

    :param value: the value adapter
    :param space: the bound sub-goal space
    :param episode_steps: the episode length
    """

    def __init__(self, value: ValueAdapter, space: SubgoalSpace, episode_steps: int) -> None:
        self.value = value
        self.space = space
        self.episode_steps = int(episode_steps)
        self.goal_dim = space.goal_dim
        #: the longest segment the value is trusted for: its longest horizon (TDM:
        #: ``max_tau + 1``), else :data:`SEGMENT_STEPS_WITHOUT_HORIZON`
        self.max_segment_steps = float(value.max_horizon or SEGMENT_STEPS_WITHOUT_HORIZON)
        #: seconds spent in the value since :meth:`start_timing`
        self.value_seconds = 0.0

    @property
    def has_steps(self) -> bool:
        return self.value.steps_unavailable is None

    def start_timing(self) -> None:
        self.value_seconds = 0.0

    def values(
        self,
        observation: np.ndarray,
        achieved_goal: np.ndarray,
        desired_goal: np.ndarray,
        horizon: int | np.ndarray,
    ) -> np.ndarray:
        """The value on ``m`` rows, checked to return one value per row."""
        started = time.perf_counter()
        values = self.value.values(observation, achieved_goal, desired_goal, horizon)
        self.value_seconds += time.perf_counter() - started
        if np.shape(values) != (len(observation),):
            raise ValueError(
                f"the value function returned shape {np.shape(values)}, "
                f"expected ({len(observation)},)"
            )
        return values

    def steps(
        self, observation: np.ndarray, achieved_goal: np.ndarray, desired_goal: np.ndarray
    ) -> np.ndarray:
        """The policy's steps on ``m`` rows (``ValueAdapter.steps``), checked and capped at
        :data:`UNREACHABLE_STEPS` so that plans never reaching still rank."""
        started = time.perf_counter()
        steps = np.asarray(self.value.steps(observation, achieved_goal, desired_goal), float)
        self.value_seconds += time.perf_counter() - started
        if steps.shape != (len(observation),):
            raise ValueError(
                f"the value's steps have shape {steps.shape}, expected ({len(observation)},)"
            )
        if np.isnan(steps).any():
            raise FloatingPointError(
                f"the value's steps are NaN for {int(np.isnan(steps).sum())} of {len(steps)} "
                "pairs: is the value function broken?"
            )
        return np.minimum(steps, UNREACHABLE_STEPS)

    def cost(self, steps: np.ndarray) -> np.ndarray:
        """Steps as plans are ranked by: those beyond ``max_segment_steps`` count
        :data:`UNVOUCHED_FACTOR` times (learned values are too optimistic far away)."""
        longest = self.max_segment_steps
        return np.where(steps > longest, longest + UNVOUCHED_FACTOR * (steps - longest), steps)

    def steps_to(self, observation: dict[str, np.ndarray], target: np.ndarray) -> float:
        """Steps from one env's state to ``target``."""
        steps = self.steps(
            observation["observation"][None], observation["achieved_goal"][None], target[None]
        )
        return float(steps[0])

    def segment_values(
        self, observation: dict[str, np.ndarray], subgoals: np.ndarray, horizon: int
    ) -> np.ndarray:
        """Values of the segments start -> s_1 -> ... -> s_n -> goal of ``c`` candidate
        plans ``(c, n, goal_dim)``, each with ``horizon`` steps, in one batched call;
        shape ``(c, n + 1)``."""
        c, n = subgoals.shape[:2]
        obs = observation["observation"]
        sub_obs = self.space.as_observation(subgoals.reshape(c * n, self.goal_dim))
        start_obs = np.broadcast_to(obs, (c, 1, *obs.shape))
        start_goal = np.broadcast_to(observation["achieved_goal"], (c, 1, self.goal_dim))
        goal = np.broadcast_to(observation["desired_goal"], (c, 1, self.goal_dim))
        froms = np.concatenate([start_obs, sub_obs.reshape(c, n, *obs.shape)], axis=1)
        values = self.values(
            froms.reshape(c * (n + 1), *obs.shape),
            np.concatenate([start_goal, subgoals], axis=1).reshape(-1, self.goal_dim),
            np.concatenate([subgoals, goal], axis=1).reshape(-1, self.goal_dim),
            horizon,
        )
        return values.reshape(c, n + 1)

    def chain_steps(self, observation: dict[str, np.ndarray], subgoals: np.ndarray) -> np.ndarray:
        """Steps expected for each segment of start -> ``s_1`` -> ... -> ``s_n`` -> goal,
        shape ``(n + 1,)``."""
        n = len(subgoals)
        obs = observation["observation"]
        sub_obs = self.space.as_observation(subgoals).reshape(n, *obs.shape)
        return self.steps(
            np.concatenate([obs[None], sub_obs]),
            np.concatenate([observation["achieved_goal"][None], subgoals]),
            np.concatenate([subgoals, observation["desired_goal"][None]]),
        )

    def prefix_steps(
        self,
        observation: dict[str, np.ndarray],
        subgoals: np.ndarray,
        failures: Failures | None = None,
    ) -> np.ndarray:
        """Ranked steps of the plans made of each candidate's first ``k = 0 .. n`` sub-goals
        (:func:`plan_steps` of :meth:`cost`), for ``c`` candidates ``(c, n, goal_dim)``, in
        one batched call; shape ``(c, n + 1)``. A last segment (to the goal) that repeats
        one of the ``failures`` counts as never reaching."""
        c, n = subgoals.shape[:2]
        obs = observation["observation"]
        flat = subgoals.reshape(c * n, self.goal_dim)
        sub_obs = self.space.as_observation(flat).reshape(c, n, *obs.shape)
        from_obs = np.concatenate([np.broadcast_to(obs, (c, 1, *obs.shape)), sub_obs[:, :-1]], 1)
        start_goal = np.broadcast_to(observation["achieved_goal"], (c, 1, self.goal_dim))
        from_goal = np.concatenate([start_goal, subgoals[:, :-1]], axis=1)
        goal = np.broadcast_to(observation["desired_goal"], (c * n + 1, self.goal_dim))
        steps = self.steps(
            np.concatenate(
                [from_obs.reshape(c * n, *obs.shape), sub_obs.reshape(-1, *obs.shape), obs[None]]
            ),
            np.concatenate([from_goal.reshape(c * n, self.goal_dim), flat, start_goal[0]]),
            np.concatenate([flat, goal]),
        )
        cost = self.cost(steps)
        chain = cost[: c * n].reshape(c, n)
        to_goal = np.concatenate(
            [np.full((c, 1), cost[-1]), cost[c * n : 2 * c * n].reshape(c, n)], axis=1
        )
        if failures:
            last_starts = np.concatenate([start_goal, subgoals], axis=1).reshape(-1, self.goal_dim)
            goals = np.broadcast_to(observation["desired_goal"], last_starts.shape)
            repeated = failures.repeats(last_starts, goals).reshape(c, n + 1)
            to_goal = np.where(repeated, UNREACHABLE_STEPS, to_goal)
        return plan_steps(chain, to_goal)
