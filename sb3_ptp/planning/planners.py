"""Planners: one interface, three ways to choose sub-goals (paper Section 3).

- :class:`PaperCEM`: the paper's K x T CEM, K - 1 sub-goals maximizing Eq. 3.
- :class:`StepCEM`: CEM over plans of 0 .. ``max_subgoals`` sub-goals, scored by the
  policy's total steps (Eq. 3 with every value read as steps).
- :class:`GraphPlanner`: the shortest path through a graph of seen states (SoRB).

Every planner keeps going straight among its candidates: the step planners score the
direct plan with every candidate, the paper's CEM scores the straight line's sub-goals.
"""

from __future__ import annotations

import inspect
import math
import time
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from sb3_ptp.common.validation import is_whole_number
from sb3_ptp.planning.cem import CEM, CEMResult, Objective, Validity
from sb3_ptp.planning.coordinates import SubgoalCoordinates, search_coordinates
from sb3_ptp.planning.failures import Failures
from sb3_ptp.planning.follow import (
    PAPER_SEGMENT_STEPS,
    Follower,
    ScheduleFollower,
    SubgoalFollower,
)
from sb3_ptp.planning.graph import GraphSearch, graph_over_seen_states
from sb3_ptp.planning.objective import AGGREGATES, planning_objective
from sb3_ptp.planning.plans import Plan
from sb3_ptp.planning.problem import UNREACHABLE_STEPS, PlanningProblem
from sb3_ptp.planning.starts import GraphStart, PriorStart, SeenStart, Start

#: CEM settings: the paper's 1000 x 15 for Eq. 3; the step objective scores every prefix
#: of a candidate (2 x max_subgoals value rows each), with fewer candidates
PAPER_CEM = dict(population_size=1000, n_iterations=15)
STEP_CEM = dict(population_size=200, n_iterations=8)


class Planner(ABC):
    """Chooses the sub-goals of one env's plan from its current observation."""

    #: whether the planner needs the policy's step counts (``ValueAdapter.steps``)
    needs_steps = True
    #: ``SubgoalSpace(keep_near_seen=None)``'s default under this planner
    keeps_near_seen = True

    def bind(self, problem: PlanningProblem, rng: np.random.Generator) -> None:
        """Set the planner up for ``problem`` (called once by ``PlanningWrapper``)."""
        if self.needs_steps and not problem.has_steps:
            raise ValueError(
                f"{type(self).__name__} plans by the steps the policy takes: "
                f"{problem.value.steps_unavailable}; or plan with PaperCEM (planner='paper')"
            )
        self.problem = problem
        self.rng = rng

    @abstractmethod
    def default_follower(self, problem: PlanningProblem) -> Follower:
        """The follower that pursues this planner's plans on ``problem`` (asked before
        :meth:`bind`)."""

    @abstractmethod
    def plan(
        self,
        observation: dict[str, np.ndarray],
        warm_start: np.ndarray | None,
        step: int,
        failures: Failures | None,
    ) -> Plan:
        """A plan from one env's ``observation`` (unbatched) to its ``desired_goal``.

        :param warm_start: ``(m, goal_dim)`` sub-goals of the previous plan still ahead
            (None: a new episode)
        :param step: the episode step (recorded in the plan)
        :param failures: segments of this episode that overran their budgets: the plan
            repeats none of them
        :raises FloatingPointError: if the plan or its values contain NaN
        """


#: the CEM arguments a planner sets itself, from its problem
_CEM_ARGS_FROM_PROBLEM = ("dim", "low", "high", "prior_mean", "prior_std", "seed")


def checked_cem_kwargs(cem_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """``cem_kwargs`` once :class:`CEM` accepts them (names and values), so that a typo in
    a config fails when the planner is built, not at the first plan."""
    settings = [
        name for name in inspect.signature(CEM).parameters if name not in _CEM_ARGS_FROM_PROBLEM
    ]
    unknown = sorted(set(cem_kwargs) - set(settings))
    if unknown:
        raise ValueError(f"unknown cem_kwargs {unknown}; CEM takes {settings}")
    CEM(1, **cem_kwargs)  # raises ValueError for a bad value
    return dict(cem_kwargs)


class _CEMPlanner(Planner):
    """A planner that runs :class:`CEM` over flat vectors of sub-goals."""

    def __init__(self, start: PriorStart | None, cem_kwargs: dict[str, Any] | None) -> None:
        self.start = PriorStart() if start is None else start
        self.cem_kwargs = checked_cem_kwargs(cem_kwargs or {})

    def bind(self, problem: PlanningProblem, rng: np.random.Generator) -> None:
        super().bind(problem, rng)
        if self.start.needs_steps and not problem.has_steps:
            raise ValueError(
                f"{type(self.start).__name__} builds a graph by the policy's steps: "
                f"{problem.value.steps_unavailable}"
            )
        self.start.bind(problem, int(rng.integers(2**63)))
        self._cems: dict[int, CEM] = {}
        self._coordinates: dict[int, SubgoalCoordinates] = {}

    def coordinates(self, n_subgoals: int) -> SubgoalCoordinates:
        """The coordinates CEM searches ``n_subgoals`` sub-goals in: the sub-goals
        themselves, or the base space of the space's density (made once per count)."""
        if n_subgoals not in self._coordinates:
            self._coordinates[n_subgoals] = search_coordinates(
                self.problem.space, n_subgoals, self.start.mean, self.start.std
            )
        return self._coordinates[n_subgoals]

    def cem(self, n_subgoals: int) -> CEM:
        """The CEM over ``n_subgoals`` sub-goals (made once per count)."""
        if n_subgoals not in self._cems:
            self._cems[n_subgoals] = CEM(
                n_subgoals * self.problem.space.goal_dim,
                **self.coordinates(n_subgoals).cem_settings(),
                seed=int(self.rng.integers(2**63)),
                **self.cem_kwargs,
            )
        return self._cems[n_subgoals]

    def search(
        self,
        n_subgoals: int,
        objective: Objective,
        start: Start,
        is_valid: Validity | None,
    ) -> CEMResult:
        """CEM's best candidate of ``n_subgoals`` sub-goals, in the coordinates of
        :meth:`coordinates`: ``objective`` and ``is_valid`` take flat sub-goals, ``start``
        is given in sub-goal space, and the result's ``solution`` is flat sub-goals (its
        ``mean`` and ``std`` stay in the searched coordinates).

        :raises RuntimeError: if CEM found no valid candidate
        """
        coordinates = self.coordinates(n_subgoals)
        start = coordinates.start(start)
        result = self.cem(n_subgoals).optimize(
            coordinates.objective(objective),
            init_mean=start.mean,
            init_std=start.std,
            transform=coordinates.transform,
            is_valid=coordinates.validity(is_valid),
            init_population=start.population,
        )
        return replace(result, solution=coordinates.subgoals(result.solution))

    def validity(
        self, n_subgoals: int, start: np.ndarray | None = None, failures: Failures | None = None
    ):
        """The space's check per sub-goal of flat candidates, ``(c, n_subgoals)``, and,
        with ``failures``, that no segment (the first from ``start``) repeats one; CEM then
        redraws the invalid sub-goals alone. None: nothing to check."""
        space = self.problem.space
        d = space.goal_dim
        if not space.checks and not failures:
            return None

        def is_valid(candidates: np.ndarray) -> np.ndarray:
            points = candidates.reshape(len(candidates), n_subgoals, d)
            valid = space.validity(points)
            valid = np.ones(points.shape[:2], bool) if valid is None else valid
            if failures:
                first = np.broadcast_to(start, (len(points), 1, d))
                sources = np.concatenate([first, points[:, :-1]], axis=1)
                repeated = failures.repeats(sources.reshape(-1, d), points.reshape(-1, d))
                valid &= ~repeated.reshape(valid.shape)
            return valid

        return is_valid


class PaperCEM(_CEMPlanner):
    """The paper's planner: K - 1 sub-goals maximizing Eq. 3 over K segments of T steps
    (:func:`planning_objective`), followed by the paper's fixed schedule. Works with any
    value, step counts or not. Each replanning has one sub-goal fewer, warm-started from
    the remaining ones. The straight line's sub-goals (evenly spaced from the state to
    the goal) are scored too, and kept where CEM finds nothing better.

    :param n_segments: K (default: enough segments of T to cover the episode)
    :param segment_steps: T (default: the value's longest horizon, or 25)
    :param aggregate: ``"sum"`` (Eq. 3) or ``"min"`` (worst segment, the reference code's)
    :param prior_weight: weight of the Gaussian prior term on the sub-goals
    :param prior_mean: mean of the prior term
    :param prior_std: standard deviation of the prior term
    :param start: where CEM's first population comes from (default :class:`PriorStart`)
    :param cem_kwargs: :class:`CEM` settings (default :data:`PAPER_CEM`)
    """

    needs_steps = False
    keeps_near_seen = False  # the paper checks sub-goals by is_valid only

    def __init__(
        self,
        n_segments: int | None = None,
        segment_steps: int | None = None,
        aggregate: str = "sum",
        prior_weight: float = 0.0,
        prior_mean: float | np.ndarray = 0.0,
        prior_std: float | np.ndarray = 1.0,
        start: PriorStart | None = None,
        cem_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(start, {**PAPER_CEM, **(cem_kwargs or {})})
        if aggregate not in AGGREGATES:
            raise ValueError(f"aggregate must be one of {AGGREGATES}, got {aggregate!r}")
        for name, count in (("n_segments (K)", n_segments), ("segment_steps (T)", segment_steps)):
            if count is not None and not (is_whole_number(count) and count >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {count}")
        self.n_segments = n_segments
        self.segment_steps = segment_steps
        self.aggregate = aggregate
        self.prior_weight = prior_weight
        self.prior_mean = prior_mean
        self.prior_std = prior_std

    def bind(self, problem: PlanningProblem, rng: np.random.Generator) -> None:
        super().bind(problem, rng)
        horizon = problem.value.max_horizon
        self.segment_steps = int(self.segment_steps or horizon or PAPER_SEGMENT_STEPS)
        if horizon is not None and self.segment_steps > horizon:
            raise ValueError(
                f"segment_steps (T={self.segment_steps}) exceeds the {horizon} steps "
                "the value function was trained for (TDM: max_tau + 1)"
            )
        if self.n_segments is None:
            self.n_segments = max(2, math.ceil(problem.episode_steps / self.segment_steps))
        self.n_segments = int(self.n_segments)

    def default_follower(self, problem: PlanningProblem) -> Follower:
        return ScheduleFollower(segment_steps=self.segment_steps)

    def score(self, observation: dict[str, np.ndarray], subgoals: np.ndarray) -> np.ndarray:
        """Eq. 3 of ``c`` candidate plans ``(c, n, goal_dim)``, shape ``(c,)``."""
        values = self.problem.segment_values(observation, subgoals, self.segment_steps)
        return planning_objective(
            values, self.aggregate, subgoals, self.prior_weight, self.prior_mean, self.prior_std
        )

    def straight(self, observation: dict[str, np.ndarray], n_subgoals: int) -> np.ndarray:
        """``n_subgoals`` sub-goals evenly spaced from the state to the goal (projected)."""
        start, goal = observation["achieved_goal"], observation["desired_goal"]
        fractions = np.arange(1, n_subgoals + 1)[:, None] / (n_subgoals + 1)
        points = start + fractions * (np.asarray(goal, float) - start)
        return self.problem.space.project_points(points)

    def plan(
        self,
        observation: dict[str, np.ndarray],
        warm_start: np.ndarray | None,
        step: int,
        failures: Failures | None,
    ) -> Plan:
        started = time.perf_counter()
        self.problem.start_timing()
        d = self.problem.goal_dim
        n = self.n_segments - 1 if warm_start is None else len(warm_start)
        subgoals, reason = np.zeros((0, d)), "no sub-goals left: straight to the goal"
        if n:
            line = self.straight(observation, n)
            is_valid = self.validity(n)
            line_valid = is_valid is None or bool(np.all(is_valid(line.reshape(1, -1))))
            line_score = self.score(observation, line[None])[0] if line_valid else -np.inf
            try:
                start = self.start.start(
                    self.problem,
                    observation,
                    n,
                    warm_start,
                    np.inf,
                    failures,
                    self.cem(n).population_size,
                )
                result = self.search(
                    n, lambda x: self.score(observation, x.reshape(len(x), n, d)), start, is_valid
                )
                best, best_score = result.solution.reshape(n, d), result.value
            except RuntimeError:  # no valid candidate
                if not line_valid:
                    raise
                best, best_score = line, -np.inf
            if line_score >= best_score:
                subgoals, reason = line, f"Eq. 3 ({self.aggregate}): the straight line's {n}"
            else:
                subgoals, reason = best, f"Eq. 3 ({self.aggregate}) over {n} sub-goals"
        values = self.problem.segment_values(observation, subgoals[None], self.segment_steps)
        objective = planning_objective(
            values,
            self.aggregate,
            subgoals[None],
            self.prior_weight,
            self.prior_mean,
            self.prior_std,
        )
        plan = Plan(
            step=step,
            start=np.array(observation["achieved_goal"], dtype=float),
            goal=np.array(observation["desired_goal"], dtype=float),
            subgoals=np.asarray(subgoals, dtype=float),
            segment_values=values[0],
            objective=float(objective[0]),
            seconds=time.perf_counter() - started,
            value_seconds=self.problem.value_seconds,
            reason=reason,
        )
        if not (np.isfinite(plan.subgoals).all() and np.isfinite(plan.segment_values).all()):
            raise FloatingPointError(
                f"the plan contains NaN or inf (sub-goals {plan.subgoals.tolist()}, values "
                f"{plan.segment_values.tolist()}): is the value function broken?"
            )
        return plan


class _StepPlanner(Planner):
    """A planner by the policy's own step counts: the fastest plan, the direct one whenever
    nothing is expected to be faster."""

    def default_follower(self, problem: PlanningProblem) -> Follower:
        return SubgoalFollower()

    @abstractmethod
    def subgoals(
        self,
        observation: dict[str, np.ndarray],
        direct: float,
        warm_start: np.ndarray | None,
        failures: Failures | None,
    ) -> tuple[np.ndarray, str]:
        """The sub-goals ``(m, goal_dim)`` of the fastest plan and why they were chosen,
        given the ranked steps of going straight (``direct``)."""

    def plan(
        self,
        observation: dict[str, np.ndarray],
        warm_start: np.ndarray | None,
        step: int,
        failures: Failures | None,
    ) -> Plan:
        started = time.perf_counter()
        problem = self.problem
        problem.start_timing()
        start, goal = observation["achieved_goal"][None], observation["desired_goal"][None]
        direct_steps = problem.steps(observation["observation"][None], start, goal)
        direct = float(problem.cost(direct_steps)[0])
        direct_failed = bool(failures) and bool(failures.repeats(start, goal)[0])
        if direct_failed:  # still the fallback when every other plan repeats a failure
            direct = UNREACHABLE_STEPS
        if warm_start is not None and not len(warm_start):
            warm_start = None
        subgoals, reason = self.subgoals(observation, direct, warm_start, failures)
        segment_steps = problem.chain_steps(observation, subgoals)
        if direct_failed and not len(subgoals):
            reason += " (going straight failed from here before; no plan avoids the failures)"
        plan = Plan(
            step=step,
            start=np.array(observation["achieved_goal"], dtype=float),
            goal=np.array(observation["desired_goal"], dtype=float),
            subgoals=np.asarray(subgoals, dtype=float),
            segment_values=-segment_steps,
            objective=-float(segment_steps.sum()),
            seconds=time.perf_counter() - started,
            value_seconds=problem.value_seconds,
            segment_steps=segment_steps,
            direct_steps=float(direct_steps[0]),
            reason=reason,
        )
        if not np.isfinite(plan.subgoals).all():
            raise FloatingPointError(f"the plan contains NaN or inf: {plan.subgoals.tolist()}")
        return plan


class StepCEM(_StepPlanner, _CEMPlanner):
    """CEM over chains of ``max_subgoals`` sub-goals, each scored by its fastest prefix
    (:meth:`PlanningProblem.prefix_steps`): the plan of its first ``k`` sub-goals for
    every ``k``, the direct plan (``k = 0``) among them, so it never prefers a plan it
    expects to be slower than going straight. Steps beyond the value's longest segment
    count ten times (learned values are too optimistic far away).

    :param max_subgoals: most sub-goals of a plan (default: enough segments of the value's
        longest to cover the episode, ``ceil(episode_steps / max_segment_steps) - 1``)
    :param start: where CEM's first population comes from (default :class:`PriorStart`)
    :param cem_kwargs: :class:`CEM` settings (default :data:`STEP_CEM`)
    """

    def __init__(
        self,
        max_subgoals: int | None = None,
        start: PriorStart | None = None,
        cem_kwargs: dict[str, Any] | None = None,
    ) -> None:
        _CEMPlanner.__init__(self, start, {**STEP_CEM, **(cem_kwargs or {})})
        if max_subgoals is not None and not (is_whole_number(max_subgoals) and max_subgoals >= 1):
            raise ValueError(f"max_subgoals must be an integer >= 1, got {max_subgoals}")
        self.max_subgoals = max_subgoals

    def bind(self, problem: PlanningProblem, rng: np.random.Generator) -> None:
        super().bind(problem, rng)
        if self.max_subgoals is None:
            segments = math.ceil(problem.episode_steps / problem.max_segment_steps)
            self.max_subgoals = max(1, segments - 1)
        self.max_subgoals = int(self.max_subgoals)

    def subgoals(
        self,
        observation: dict[str, np.ndarray],
        direct: float,
        warm_start: np.ndarray | None,
        failures: Failures | None,
    ) -> tuple[np.ndarray, str]:
        n, d = self.max_subgoals, self.problem.goal_dim
        if warm_start is not None:  # padded with the goal
            padding = np.broadcast_to(observation["desired_goal"], (n, d))
            warm_start = np.concatenate([warm_start, padding])[:n]
        cem = self.cem(n)
        start = self.start.start(
            self.problem, observation, n, warm_start, direct, failures, cem.population_size
        )
        try:
            result = self.search(
                n,
                lambda x: (
                    -self.problem.prefix_steps(observation, x.reshape(len(x), n, d), failures).min(
                        1
                    )
                ),
                start,
                self.validity(n, observation["achieved_goal"], failures),
            )
        except RuntimeError:  # no valid candidate in any iteration
            return np.empty((0, d)), "direct: CEM found no candidate with valid sub-goals"
        best = result.solution.reshape(n, d)
        totals = self.problem.prefix_steps(observation, best[None], failures)[0]
        k = int(np.argmin(totals))  # the fewest sub-goals among equally fast plans
        if not k:
            return best[:0], f"direct: {direct:.1f} steps, no plan with sub-goals expected faster"
        return best[:k], f"{k} sub-goals: {totals[k]:.1f} steps against {direct:.1f} going straight"


class GraphPlanner(_StepPlanner):
    """The shortest path through a graph of seen states by the policy's step counts
    (:class:`~sb3_ptp.planning.graph.GraphSearch`), edges cut at the value's longest
    segment; the waypoints are the sub-goals.

    :param n_nodes: nodes drawn from the seen states
    :param nodes: how: ``"centred"`` (spread over them, each in the middle of the states
        it stands for), ``"spread"`` or ``"uniform"`` (:class:`GraphSearch`)
        (:class:`~sb3_ptp.planning.graph.GraphSearch`)
    :param waypoint_steps: steps every waypoint costs on top of the value's count, since
        the policy must arrive at it before it is passed. Default: the value's
        ``arrival_steps`` (a TDM's count stops ``tolerance`` short of arriving:
        :func:`~sb3_ptp.planning.values.arrival_steps`); for a value without a horizon,
        whose step counts read about one step to every point within its reward's
        threshold, :data:`~sb3_ptp.planning.follow.REACH_STEPS`
    """

    keeps_near_seen = False  # the nodes are seen states

    def __init__(
        self, n_nodes: int = 300, nodes: str = "centred", waypoint_steps: float | None = None
    ) -> None:
        self.n_nodes = n_nodes
        self.nodes = nodes
        self.waypoint_steps = waypoint_steps
        self.graph: GraphSearch | None = None

    def bind(self, problem: PlanningProblem, rng: np.random.Generator) -> None:
        super().bind(problem, rng)
        self.graph = graph_over_seen_states(
            problem, self.n_nodes, self.nodes, self.waypoint_steps, int(rng.integers(2**63))
        )

    def default_follower(self, problem: PlanningProblem) -> Follower:
        """A value without a horizon (HER) passes waypoints only once the policy stops
        closing in on them (``reach_rule="stopped"``; see :class:`SubgoalFollower`)."""
        if problem.value.has_horizon:
            return SubgoalFollower()
        return SubgoalFollower(reach_rule="stopped")

    def subgoals(
        self,
        observation: dict[str, np.ndarray],
        direct: float,
        warm_start: np.ndarray | None,
        failures: Failures | None,
    ) -> tuple[np.ndarray, str]:
        cut = failures.repeats if failures else None
        subgoals, _, reason = self.graph.search(observation, direct, cut)
        return subgoals, reason


#: ``PlanningWrapper(planner=...)``'s preset names
PRESETS: dict[str, type[Planner]] = {"cem": StepCEM, "graph": GraphPlanner, "paper": PaperCEM}
#: the names a config gives CEM starts (``{"name": "graph", "n_nodes": 300}``)
STARTS: dict[str, type[PriorStart]] = {"prior": PriorStart, "seen": SeenStart, "graph": GraphStart}


def _named(spec: str | Mapping[str, Any], kinds: Mapping[str, type], what: str) -> Any:
    """The object a name or a mapping ``{"name": name, **arguments}`` stands for."""
    arguments = {"name": spec} if isinstance(spec, str) else dict(spec)
    name = arguments.pop("name", None)
    if name not in kinds:
        raise ValueError(f"{what} must be one of {sorted(kinds)}, got {name!r}")
    if what == "planner" and isinstance(arguments.get("start"), (str, Mapping)):
        arguments["start"] = _named(arguments["start"], STARTS, "start")
    accepted = set(inspect.signature(kinds[name]).parameters)
    unknown = sorted(set(arguments) - accepted)
    if unknown:
        raise ValueError(
            f"unknown {what} argument(s) {unknown} for {kinds[name].__name__}; it takes "
            f"{sorted(accepted)}"
        )
    return kinds[name](**arguments)


def make_planner(planner: str | Mapping[str, Any] | Planner) -> Planner:
    """The planner of a preset name (:data:`PRESETS`), of a mapping ``{"name": preset,
    **arguments}`` as a config gives it (its ``start`` may be a name or mapping of
    :data:`STARTS`), or ``planner`` itself."""
    if isinstance(planner, Planner):
        return planner
    if not isinstance(planner, (str, Mapping)):
        raise TypeError(f"planner must be a Planner, a preset name or a mapping, got {planner!r}")
    if isinstance(planner, Mapping) and "name" not in planner:
        planner = {"name": "cem", **planner}
    return _named(planner, PRESETS, "planner")
