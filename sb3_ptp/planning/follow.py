"""Followers: how the policy pursues the current sub-goal, when it counts as reached, how
long it may take, and what horizon a TDM is told.

- :class:`SubgoalFollower` (the step planners'): a sub-goal is passed once the value
  says it is there; a segment that overruns its budget redoes the plan and is remembered
  as failed; the policy is told the steps left of the segment's budget.
- :class:`ScheduleFollower` (the paper's): K segments of T steps; every T steps the plan
  is redone with one sub-goal fewer.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sb3_ptp.planning.failures import Failures
from sb3_ptp.planning.objective import steps_needed
from sb3_ptp.planning.plans import Plan
from sb3_ptp.planning.problem import PlanningProblem

#: a sub-goal counts as reached once the value expects at most this many steps to it
REACH_STEPS = 2.0
#: a segment may take this many times the steps planned for it (plus one)
BUDGET_FACTOR = 1.5
#: a segment to the goal that overran counts as failed only while the value still expects
#: more than this share of the steps planned for it (going straight is the policy alone)
STUCK_FRACTION = 0.5
#: a policy closing in on its sub-goal by less than this fraction of the distance per step
#: has stopped closing (``reach_rule="stopped"``)
CLOSING_FRACTION = 0.05
#: the lead distance in multiples of the reward's success radius: just outside it, where a
#: sparse-reward policy still moves (1.2 and 1.5 alike on the tuning set)
LEAD_FACTOR = 1.2
#: the paper's T, for values without a horizon
PAPER_SEGMENT_STEPS = 25
REACH_RULES = ("value", "stopped")

#: ``replan(passed)``: plan anew from the current state, warm-started from the sub-goals
#: still ahead (after the first one where ``passed``)
Replan = Callable[[bool], Plan]


@dataclass
class EpisodeState:
    """What one env's episode has planned and pursued so far."""

    goal: np.ndarray
    failures: Failures | None = None
    subgoals: np.ndarray | None = None
    steps_left: int = 0
    episode_step: int = 0
    plans: list[Plan] = field(default_factory=list)
    #: where the segment to the current target began, and the steps it was expected to take
    segment_start: np.ndarray | None = None
    segment_steps: float = 0.0
    #: at the previous step: the achieved goal and the target
    last_achieved: np.ndarray | None = None
    last_target: np.ndarray | None = None


class Follower(ABC):
    """Drives the policy toward the current sub-goal of a plan."""

    #: whether it reads the policy's step counts (``ValueAdapter.steps``) or horizons
    needs_steps = True

    def bind(self, problem: PlanningProblem) -> None:
        self.problem = problem

    @abstractmethod
    def begin(self, state: EpisodeState, plan: Plan) -> None:
        """Start pursuing a freshly made ``plan``."""

    @abstractmethod
    def step(
        self,
        state: EpisodeState,
        observation: dict[str, np.ndarray],
        replan: Replan,
        planned: bool,
    ) -> tuple[np.ndarray, int]:
        """The policy's target and the horizon it is told at this step of one env
        (``planned``: a plan was made at this step already); may call ``replan``."""


class ScheduleFollower(Follower):
    """The paper's schedule: pursue each sub-goal for T steps, telling a TDM the steps left
    of the segment, then redo the plan with one sub-goal fewer.

    :param segment_steps: T (default: the value's longest horizon, or 25)
    :param adaptive_horizon: tell the policy the steps it needs to reach its target by the
        value (:func:`steps_needed`) instead of the steps left, and end a segment when that
        is a single step: a TDM told the steps left takes all of them (not in the paper)
    """

    def __init__(self, segment_steps: int | None = None, adaptive_horizon: bool = False) -> None:
        self.segment_steps = segment_steps
        self.adaptive_horizon = adaptive_horizon
        self.needs_steps = adaptive_horizon

    def bind(self, problem: PlanningProblem) -> None:
        super().bind(problem)
        horizon = problem.value.max_horizon
        self.segment_steps = int(self.segment_steps or horizon or PAPER_SEGMENT_STEPS)
        if self.segment_steps < 1:
            raise ValueError(f"segment_steps (T) must be >= 1, got {self.segment_steps}")
        if self.adaptive_horizon and not problem.value.has_horizon:
            raise ValueError(
                f"adaptive_horizon needs a value function with a horizon (TDM); "
                f"{type(problem.value).__name__} has none"
            )
        if self.adaptive_horizon and problem.value.tolerance is None:
            raise ValueError(
                "adaptive_horizon needs the value a shorter horizon may lose: "
                f"{type(problem.value).__name__} has no tolerance"
            )

    def begin(self, state: EpisodeState, plan: Plan) -> None:
        state.subgoals = plan.subgoals
        state.steps_left = self.segment_steps

    def _steps_needed(
        self, observation: dict[str, np.ndarray], target: np.ndarray, steps_left: int
    ) -> int:
        obs = observation["observation"]
        values = self.problem.values(
            np.broadcast_to(obs, (steps_left, *obs.shape)),
            np.broadcast_to(observation["achieved_goal"], (steps_left, len(target))),
            np.broadcast_to(target, (steps_left, len(target))),
            np.arange(1, steps_left + 1),
        )
        return steps_needed(values, self.problem.value.tolerance)

    def step(
        self,
        state: EpisodeState,
        observation: dict[str, np.ndarray],
        replan: Replan,
        planned: bool,
    ) -> tuple[np.ndarray, int]:
        if not planned and state.steps_left == 0:
            if len(state.subgoals):
                replan(True)
            else:
                state.steps_left = self.segment_steps
        while True:
            target = state.subgoals[0] if len(state.subgoals) else state.goal
            if not self.adaptive_horizon:
                horizon = state.steps_left
                break
            horizon = self._steps_needed(observation, target, state.steps_left)
            if horizon > 1 or state.steps_left == 1 or not len(state.subgoals):
                break
            replan(True)  # reached: on to the next sub-goal
        state.steps_left -= 1
        return target, horizon


class SubgoalFollower(Follower):
    """Pursue each sub-goal until the value says it is there, within a budget.

    :param reach_steps: a sub-goal counts as reached once the value expects at most this
        many steps to it; the plan is then redone from there
    :param reach_rule: ``"value"``: pass a reached sub-goal at once; ``"stopped"``: only
        once the policy stops closing in on it. A value without a horizon input (HER)
        reads about one step for every point within a step or two, round a corner too, and
        a waypoint passed that early aims the policy across the corner
    :param lead: with ``"stopped"``, aim the policy past a reached sub-goal it is held to
        (:meth:`lead`), since a sparse-reward policy slows down once its target is within
        the reward's threshold (needs the value's ``success_radius``)
    :param budget_factor: a segment may take this many times the steps planned for it
        (plus one) before the plan is redone and the segment remembered as failed
    """

    def __init__(
        self,
        reach_steps: float = REACH_STEPS,
        reach_rule: str = "value",
        lead: bool = True,
        budget_factor: float = BUDGET_FACTOR,
    ) -> None:
        if reach_rule not in REACH_RULES:
            raise ValueError(f"reach_rule must be one of {REACH_RULES}, got {reach_rule!r}")
        if not reach_steps >= 1:
            raise ValueError(f"reach_steps must be >= 1, got {reach_steps}")
        if not budget_factor >= 1:
            raise ValueError(f"budget_factor must be >= 1, got {budget_factor}")
        self.reach_steps = float(reach_steps)
        self.reach_rule = reach_rule
        self.use_lead = lead
        self.budget_factor = float(budget_factor)
        self.lead_distance = 0.0

    def bind(self, problem: PlanningProblem) -> None:
        super().bind(problem)
        if not problem.has_steps:
            raise ValueError(
                f"SubgoalFollower needs the steps the policy takes: "
                f"{problem.value.steps_unavailable}; or follow with ScheduleFollower"
            )
        radius = problem.value.success_radius if self.reach_rule == "stopped" else None
        self.lead_distance = LEAD_FACTOR * radius if (self.use_lead and radius) else 0.0

    def budget(self, steps: float) -> int:
        """Steps a segment expected to take ``steps`` may run before the plan is redone."""
        return math.ceil(self.budget_factor * min(steps, self.problem.max_segment_steps)) + 1

    def begin(self, state: EpisodeState, plan: Plan) -> None:
        state.subgoals = plan.subgoals
        state.steps_left = self.budget(plan.segment_steps[0])
        state.segment_start, state.segment_steps = plan.start, float(plan.segment_steps[0])

    def _target(
        self, state: EpisodeState, observation: dict[str, np.ndarray]
    ) -> tuple[np.ndarray, float]:
        target = state.subgoals[0] if len(state.subgoals) else state.goal
        return target, self.problem.steps_to(observation, target)

    def counts_as_reached(self, state: EpisodeState, achieved: np.ndarray, steps: float) -> bool:
        """Whether the current target, ``steps`` away by the value, counts as reached:
        within ``reach_steps`` (with ``"stopped"``: and no longer closing in on it), unless
        leaving that sub-goal for the target after it repeats a segment that failed, since
        that value is the kind that was wrong here."""
        if steps > self.reach_steps:
            return False
        closing = self.reach_rule == "stopped" and len(state.subgoals) > 0
        if closing and not self._stopped_closing(state, achieved):
            return False
        if not (state.failures and len(state.subgoals)):
            return True
        following = state.subgoals[1] if len(state.subgoals) > 1 else state.goal
        return not state.failures.repeats(achieved[None], following[None])[0]

    @staticmethod
    def _stopped_closing(state: EpisodeState, achieved: np.ndarray) -> bool:
        """Whether the policy no longer gets closer to its sub-goal: within the length of
        its last step of it, or it pursued it last step and gained less than
        :data:`CLOSING_FRACTION` of the distance."""
        if state.last_achieved is None:
            return True
        distance = float(np.linalg.norm(achieved - state.subgoals[0]))
        if distance <= float(np.linalg.norm(achieved - state.last_achieved)):
            return True
        if state.last_target is None or not np.array_equal(state.last_target, state.subgoals[0]):
            return False  # not pursued last step
        before = float(np.linalg.norm(state.last_achieved - state.last_target))
        return distance >= (1 - CLOSING_FRACTION) * before

    def lead(self, achieved: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
        """Where the policy is aimed at a ``subgoal`` nearer than ``lead_distance``: that far
        along the ray from ``achieved`` through it, so that a policy which treats every
        target within its reward's threshold as done keeps moving through it. The aim is a
        direction, not a sub-goal: neither clipped to the bounds nor checked."""
        offset = subgoal - achieved
        distance = float(np.linalg.norm(offset))
        if distance == 0.0 or distance >= self.lead_distance:
            return subgoal
        return achieved + offset * (self.lead_distance / distance)

    def step(
        self,
        state: EpisodeState,
        observation: dict[str, np.ndarray],
        replan: Replan,
        planned: bool,
    ) -> tuple[np.ndarray, int]:
        achieved = np.array(observation["achieved_goal"], dtype=float)
        target, steps = self._target(state, observation)
        reached = self.counts_as_reached(state, achieved, steps)
        overran = state.steps_left <= 0 and not reached
        if not planned and ((len(state.subgoals) and reached) or overran):
            got_nowhere = steps > STUCK_FRACTION * state.segment_steps
            failed = overran and state.failures is not None
            failed = failed and (len(state.subgoals) > 0 or got_nowhere)
            if failed:  # from where the segment began, and from where it got stuck
                state.failures.add(state.segment_start, target)
                state.failures.add(achieved, target)
            replan(reached or failed)
            target, steps = self._target(state, observation)
        while len(state.subgoals) and self.counts_as_reached(state, achieved, steps):
            state.subgoals = state.subgoals[1:]
            target, steps = self._target(state, observation)
            state.steps_left = self.budget(steps)
            state.segment_start, state.segment_steps = achieved, steps
        told = state.steps_left
        state.last_achieved, state.last_target = achieved, target.copy()
        if self.lead_distance and len(state.subgoals) and steps <= self.reach_steps:
            target = self.lead(achieved, target)  # held although the value calls it reached
        state.steps_left -= 1
        longest = self.problem.value.max_horizon or self.problem.episode_steps
        return target, max(min(told, longest), 1)
