"""``PlanningWrapper``: sub-goal planning (paper Section 3, Eq. 3) around a goal-conditioned
SB3 model, behaving like an SB3 model (``predict``) so ``evaluate_policy`` works unchanged.

Two objectives:

- ``"steps"`` (default): every model's value is read as the steps its policy needs
  (``ValueAdapter.steps``). A plan has from 0 up to ``max_subgoals`` sub-goals and is
  scored by its total steps (:func:`plan_steps`); every candidate also scores the plans
  made of its first ``k`` sub-goals, the direct plan (``k = 0``) among them, so the
  wrapper never prefers a plan it expects to be slower than going straight. The policy
  pursues each sub-goal until the value says it is there (a TDM is told the steps left
  of the segment's budget), and the plan is redone from there, or when a segment
  overruns its budget. The sub-goals come from CEM (``planner="cem"``) or from a
  shortest path through a graph of seen states (``planner="graph"``,
  :mod:`sb3_ptp.planning.graph`).
- ``"value"``: the paper's fixed schedule. An episode is split into ``n_segments`` (K)
  segments of ``segment_steps`` (T) steps; CEM chooses K - 1 sub-goals maximizing Eq. 3;
  the policy pursues the first sub-goal for T steps (a TDM is told the steps left), then
  the plan is redone with one sub-goal fewer, warm-started from the remaining ones. With
  ``adaptive_horizon`` the policy is told the steps it needs instead, and a segment ends
  as soon as its sub-goal is reached.
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_ptp.common.validation import is_whole_number
from sb3_ptp.planning.cem import CEM
from sb3_ptp.planning.graph import GraphSearch, replay_buffer_states
from sb3_ptp.planning.objective import plan_steps, planning_objective, steps_needed
from sb3_ptp.planning.options import check_options
from sb3_ptp.planning.plans import FAILED_REGION_FRACTION, Plan, PlanStats, repeats_failure
from sb3_ptp.planning.support import SeenStates
from sb3_ptp.planning.values import (
    GOAL_KEYS,
    TDM,
    FunctionValue,
    ValueAdapter,
    ValueFunction,
    check_goal_conditioned,
    make_value_adapter,
)

PointFunction = Callable[[np.ndarray], np.ndarray]
#: seen states kept (drawn uniformly from the distinct ones) for ``cem_start="seen"``
CEM_SEED_STATES = 5000
#: CEM settings per objective: the paper's 1000 x 15 for Eq. 3; the step objective scores
#: every prefix of a candidate (2 x max_subgoals value rows each), with fewer candidates
DEFAULT_CEM = {"value": (1000, 15), "steps": (200, 8)}
#: a segment to the goal that overran counts as failed (``avoid_failed``) only while the
#: value still expects more than this share of the steps planned for it
STUCK_FRACTION = 0.5
#: steps standing for "never": finite, so that plans that never reach still rank
UNREACHABLE_STEPS = 1e6
#: how much more a step beyond ``max_segment_steps`` costs than one within it: the value
#: cannot vouch for those, so chains of segments it can judge win
UNVOUCHED_FACTOR = 10.0
#: a policy closing in on its sub-goal by less than this fraction of the distance per step
#: has stopped closing (``reach_rule="stopped"``)
CLOSING_FRACTION = 0.05
#: ``lead_distance``'s default in multiples of the reward's success radius: just outside
#: it, where a sparse-reward policy still moves (1.2 and 1.5 measured alike, 78% without)
LEAD_FACTOR = 1.2
#: the paper's T: the segments of ``objective="value"`` for values without a horizon
PAPER_SEGMENT_STEPS = 25
#: ``max_segment_steps`` of ``objective="steps"`` for values without a horizon (HER): half
#: the paper's T. Their actors miss turns that their critics count about right; with 25,
#: CEM left TD3+HER at 28% where it alone reached 40% (docs/planning.md)
SEGMENT_STEPS_WITHOUT_HORIZON = 12
#: CEM's first spread around 0 for an unbounded goal space with a projection (a VAE's
#: latent space: the paper's N(0, 1.5^2 I))
LATENT_INIT_STD = 1.5


def _has_filled_buffer(model: Any) -> bool:
    """Whether the model has a replay buffer with at least one transition."""
    buffer = getattr(model, "replay_buffer", None)
    return buffer is not None and (buffer.full or buffer.pos > 0)


def _time_limit(model: Any) -> int | None:
    """The time limit of the model's env, if it has an env with one."""
    env = model.get_env() if hasattr(model, "get_env") else None
    if env is None:
        return None
    spec = env.get_attr("spec", indices=[0])[0]
    return None if spec is None else spec.max_episode_steps


@dataclass
class _EnvPlanState:
    """Planning state of one env of a VecEnv."""

    goal: np.ndarray | None = None
    subgoals: np.ndarray | None = None
    steps_left: int = 0
    episode_step: int = 0
    plans: list[Plan] = field(default_factory=list)
    #: where the segment to the current target began, and the steps it was expected to take
    segment_start: np.ndarray | None = None
    segment_steps: float = 0.0
    #: ``(where, subgoal)`` of each segment of this episode that overran its budget
    failures: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    #: at the previous step: the achieved goal and the target
    last_achieved: np.ndarray | None = None
    last_target: np.ndarray | None = None


class PlanningWrapper:
    """Plan sub-goals for a goal-conditioned SB3 model (Planning TDM, Eq. 3).

    :param model: the trained goal-conditioned model (``sb3_ptp.TDM``, or TD3, DDPG or
        SAC trained with HER); only its ``predict`` and ``observation_space`` are used
        when ``value_fn`` is given
    :param objective: ``"steps"`` (default: plans of 0 .. ``max_subgoals`` sub-goals
        scored by their total steps, :func:`plan_steps`) or ``"value"`` (the paper's K
        segments of T steps scored by Eq. 3, :func:`planning_objective`)
    :param planner: where ``"steps"`` plans come from: ``"cem"`` or ``"graph"`` (shortest
        path over seen states, :class:`~sb3_ptp.planning.graph.GraphSearch`)
    :param max_subgoals: most sub-goals of a ``"steps"`` CEM plan; default: enough
        segments of ``max_segment_steps`` to cover the episode,
        ``ceil(episode_steps / max_segment_steps) - 1`` (3 for a ``max_tau=25`` TDM, or a
        HER model, on a 100-step episode)
    :param episode_steps: the episode length the defaults are derived from (default: the
        time limit of the model's env, else 100)
    :param n_segments: K of ``"value"``; default ``max_subgoals + 1``
    :param segment_steps: T of ``"value"``; default the value's longest horizon, or 25
    :param value_fn: value ``V(s, g, T)``: a ``ValueAdapter``, or a function
        ``fn(observation, achieved_goal, desired_goal, horizon) -> (n,)`` on numpy
        batches (``"value"`` only: a function has no steps; wrap it in ``FunctionValue``
        with a ``steps_fn``); default: derived from ``model`` (``make_value_adapter``,
        with ``horizon_tolerance`` and ``reach_tolerance`` for a TDM)
    :param aggregate: ``"value"``: ``"sum"`` (Eq. 3) or ``"min"`` (worst segment)
    :param prior_weight: ``"value"``: weight of the Gaussian prior term on the sub-goals
    :param prior_mean: mean of the prior term
    :param prior_std: standard deviation of the prior term
    :param population_size: CEM candidates per iteration (default: :data:`DEFAULT_CEM`)
    :param n_iterations: CEM iterations per planning (default: :data:`DEFAULT_CEM`)
    :param elite_fraction: CEM elite fraction
    :param smoothing: CEM smoothing of the distribution updates
    :param init_std: spread of CEM's Gaussian (warm starts, and the first population
        when there are no bounds); default: a quarter of the bounds' width, or
        :data:`LATENT_INIT_STD` without bounds when ``project`` is given (CEM without
        bounds, projection or ``init_std`` raises)
    :param init_mean: centre of CEM's first Gaussian where there are no bounds (a VAE's
        latent prior: ``vae.prior_mean`` with ``init_std=vae.prior_std``)
    :param cem_start: where CEM's first population comes from: ``"gaussian"`` (default:
        uniform over the bounds, or the Gaussian of ``init_mean`` and ``init_std``) or
        ``"seen"`` (every sub-goal drawn from the seen states): for a latent space whose
        images lie on a thin sheet that the prior's draws miss, and project onto one
        useless point (``docs/vae.md``); or ``"graph"`` (``objective="steps"``): the first
        Gaussian is centred on the shortest path of a graph over the seen states, built as
        for ``planner="graph"`` (:meth:`graph_start`; in place of the previous plan's warm
        start), with the nodes' spacing as its spread; that path is itself scored, so CEM
        refines the graph's plan and never keeps one its objective scores worse
    :param goal_low: lower bounds of the sub-goal space (default: the model's
        ``desired_goal`` space bounds where finite, else the range of the seen states'
        achieved goals)
    :param goal_high: upper bounds of the sub-goal space
    :param is_valid: validity of sub-goals, ``points (..., goal_dim) -> bool (...)``;
        candidates with an invalid sub-goal are rejected (the paper's state penalty), and
        so are graph nodes
    :param project: projection ``points (m, goal_dim) -> (m, goal_dim)``, applied to
        every candidate sub-goal before it is scored (paper Section 4; the chosen
        sub-goals are thereby projected too) and to every graph node
    :param subgoal_to_observation: the policy observation of a state whose achieved goal
        is a sub-goal, ``(m, goal_dim) -> (m, *obs_shape)``; default identity, which
        needs observation and goal of the same shape
    :param reach_steps: ``"steps"``: a sub-goal counts as reached (and the plan is
        redone from there) once the value expects at most this many steps to it
    :param reach_rule: ``"steps"``: when a sub-goal the value calls reached (within
        ``reach_steps``) is passed: ``"value"``, at once; ``"stopped"``, once the policy
        stops closing in on it (it is within its last step's length of it, or gained less
        than :data:`CLOSING_FRACTION` of the distance in a step of pursuing it). A value
        without a horizon input (HER) resolves short distances poorly: it reads about one
        step for every point within a step or two, those round a corner too, and a
        waypoint passed that early aims the policy at the next one across the corner.
        Default: ``"stopped"`` for ``planner="graph"`` with such a value, else ``"value"``
        (TDM's value counts single steps; CEM with a HER value is unmeasured with it;
        docs/planning.md)
    :param waypoint_steps: ``planner="graph"``: steps every waypoint of a path costs on top
        of the value's count (:class:`~sb3_ptp.planning.graph.GraphSearch`). A HER value
        reads about one step to every point within its reward's threshold, so it counts a
        chain of short hops as almost free, while a policy held to each waypoint by
        ``reach_rule="stopped"`` walks all of it; uncharged, the graph chose such chains,
        which the policy could not follow round corners (TD3+HER 100k seed 2: 34% against
        79% alone; 98% charged, docs/planning.md). Default: ``reach_steps`` with
        ``reach_rule="stopped"``, else 0
    :param lead_distance: ``reach_rule="stopped"``: while the value calls the current
        sub-goal reached but the rule holds it (the policy still closes in), and the
        sub-goal is nearer than this, aim the policy at the point this far away on the ray
        from the achieved goal through it (:meth:`lead`). A policy trained with a sparse
        reward slows down once its target is within the reward's threshold, so it stopped
        short of waypoints at corners and was sent on across them (graph around TD3+HER 40k
        seed 1, long family: 78% unled, 91% led; docs/planning.md). Default:
        :data:`LEAD_FACTOR` times the value's ``success_radius`` (the sparse reward's
        threshold, probed from the model's env) with ``reach_rule="stopped"``, else 0 (no
        lead; so too where the radius is unknown)
    :param budget_factor: ``"steps"``: a segment may take this many times the steps
        planned for it (plus one) before the plan is redone
    :param avoid_failed: ``"steps"``: after a segment overran its budget, no plan for the
        rest of the episode has a segment from near where it failed to near its target
        (:func:`repeats_failure`): the value was wrong about it. A failed last segment (or
        direct plan) counts as never reaching the goal, so the direct plan stays the
        fallback; a sub-goal the value calls reached is still pursued if going on from
        there would repeat a failure
    :param failed_region: ``avoid_failed``'s repeat radius, as a fraction of the failed
        segment's length (default :data:`FAILED_REGION_FRACTION`): larger rules out more
        of the plans near a failure (docs/planning.md measures 0.5 and 1.0)
    :param seen_states: states the agent has seen, a dict with ``"observation"`` and
        ``"achieved_goal"`` arrays: the graph's nodes, and what ``keep_near_seen`` keeps
        CEM's sub-goals near; default: the model's replay buffer, if it has a filled one
    :param keep_near_seen: reject CEM sub-goals farther from every seen state than the
        states are from each other (:class:`~sb3_ptp.planning.support.SeenStates`): a
        value is only trustworthy where it was trained. Default: on for ``"steps"``
        without ``project``, off for ``"value"`` (the paper's setting) and with a
        projection (which moves every candidate to where the encoder's data lie; the
        seen-state check on top would redraw, and re-project, most candidates); without
        seen states it is off, with a warning
    :param snap_to_seen: ``planner="cem"`` only: move every CEM candidate's sub-goals onto
        their nearest seen states
        (:meth:`~sb3_ptp.planning.support.SeenStates.nearest`, after ``project``) before
        they are scored, so that CEM's plans, like the graph's, pass only through states
        the agent has been in: the seen-state check alone lets through sub-goals a hair
        inside a wall, where a learned value extrapolates that they are close to
        everything. Off by default: on the grid it helped only together with
        ``failed_region=1.0``, which costs more cells than it fixes (docs/planning.md);
        without seen states it is an error
    :param n_graph_nodes: ``planner="graph"``: nodes drawn from ``seen_states``
    :param max_segment_steps: ``"steps"``: the longest segment the value is trusted for:
        the graph's longest edge, and in CEM plans each step beyond it counts
        :data:`UNVOUCHED_FACTOR` times (learned values are too optimistic far away, and
        a planner exploits that); default: the value's longest horizon (TDM: ``max_tau +
        1``), or :data:`SEGMENT_STEPS_WITHOUT_HORIZON` (12; with ``objective="value"``,
        where it only sets ``max_subgoals``' default, :data:`PAPER_SEGMENT_STEPS`)
    :param advance_distance: ``"value"``: if given, a segment also ends (and the plan is
        redone) as soon as the achieved goal is within this distance of the current
        sub-goal; None (default) keeps every segment T steps long, as the paper and
        reference code did
    :param adaptive_horizon: ``"value"``: tell the policy, at every step, the steps it
        needs to reach its target by the value function (:func:`steps_needed`) instead of
        the steps left in the segment, and end a segment (redoing the plan) when that is a
        single step. Needs a value that depends on the horizon. Off by default (the
        paper's fixed segments); ``"steps"`` always does this
    :param horizon_tolerance: the value a shorter horizon may lose in :func:`steps_needed`
        and in TDM's step counts, in the value's units (for a vectorized TDM: summed
        distances; 0.2 suits the pointmass, 0.25 units per step; scale it with the task's
        distances)
    :param reach_tolerance: the value left at TDM's longest horizon that still counts as
        reaching a goal in its step counts (:func:`~sb3_ptp.planning.values.tdm_steps`)
    :param policy_horizon: ``"steps"``: the horizon a policy with one (TDM) is told while
        it pursues a target, capped at the value's longest horizon: ``"budget"`` (default),
        the steps left of the segment's budget (``budget_factor`` times its expected
        steps, counting down as TDM's horizon does in training and in the paper's fixed
        segments), or ``"estimate"``, the value's steps to the target, estimated anew at
        every step (the default before; a TDM told too few steps heads straight for its
        target and presses into walls). No effect on policies without a horizon input
    :param seed: seed of the planner's random generator
    """

    def __init__(
        self,
        model: Any,
        objective: str = "steps",
        planner: str = "cem",
        max_subgoals: int | None = None,
        episode_steps: int | None = None,
        n_segments: int | None = None,
        segment_steps: int | None = None,
        value_fn: ValueAdapter | ValueFunction | None = None,
        aggregate: str = "sum",
        prior_weight: float = 0.0,
        prior_mean: float | np.ndarray = 0.0,
        prior_std: float | np.ndarray = 1.0,
        population_size: int | None = None,
        n_iterations: int | None = None,
        elite_fraction: float = 0.05,
        smoothing: float = 0.0,
        init_std: float | np.ndarray | None = None,
        init_mean: float | np.ndarray = 0.0,
        cem_start: str = "gaussian",
        goal_low: float | np.ndarray | None = None,
        goal_high: float | np.ndarray | None = None,
        is_valid: PointFunction | None = None,
        project: PointFunction | None = None,
        subgoal_to_observation: PointFunction | None = None,
        reach_steps: float = 2.0,
        reach_rule: str | None = None,
        waypoint_steps: float | None = None,
        lead_distance: float | None = None,
        budget_factor: float = 1.5,
        avoid_failed: bool = True,
        failed_region: float = FAILED_REGION_FRACTION,
        seen_states: dict[str, np.ndarray] | None = None,
        keep_near_seen: bool | None = None,
        snap_to_seen: bool = False,
        n_graph_nodes: int = 300,
        max_segment_steps: float | None = None,
        advance_distance: float | None = None,
        adaptive_horizon: bool = False,
        horizon_tolerance: float = 0.2,
        reach_tolerance: float = 1.0,
        policy_horizon: str | None = None,
        seed: int | None = None,
    ) -> None:
        check_options(
            objective=objective,
            planner=planner,
            cem_start=cem_start,
            aggregate=aggregate,
            policy_horizon=policy_horizon,
            reach_rule=reach_rule,
            snap_to_seen=snap_to_seen,
            waypoint_steps=waypoint_steps,
            value_only=dict(
                n_segments=n_segments,
                segment_steps=segment_steps,
                prior_weight=prior_weight or None,
                advance_distance=advance_distance,
                adaptive_horizon=adaptive_horizon or None,
            ),
            reach_steps=reach_steps,
            budget_factor=budget_factor,
            horizon_tolerance=horizon_tolerance,
            failed_region=failed_region,
        )
        self.observation_space = check_goal_conditioned(model.observation_space)
        goal_space = self.observation_space["desired_goal"]
        if len(goal_space.shape) != 1:
            raise TypeError(f"the goal space must be 1-D, got shape {goal_space.shape}")
        if isinstance(value_fn, ValueAdapter):
            self.value = value_fn
        elif callable(value_fn):
            self.value = FunctionValue(value_fn, self.observation_space)
        elif value_fn is None:
            adapter_kwargs = (
                dict(tolerance=horizon_tolerance, reach=reach_tolerance)
                if isinstance(model, TDM)
                else {}
            )
            self.value = make_value_adapter(model, **adapter_kwargs)
        else:
            raise TypeError(f"value_fn must be a ValueAdapter or a callable, got {value_fn!r}")
        if objective == "steps" and self.value.steps_unavailable:
            raise ValueError(
                "objective='steps' needs the steps the policy takes: "
                f"{self.value.steps_unavailable}; or plan with objective='value'"
            )
        if adaptive_horizon and not self.value.has_horizon:
            raise ValueError(
                f"adaptive_horizon needs a value function with a horizon (TDM); "
                f"{type(self.value).__name__} has none"
            )
        horizon = self.value.max_horizon
        if max_segment_steps is None:
            without = SEGMENT_STEPS_WITHOUT_HORIZON if objective == "steps" else PAPER_SEGMENT_STEPS
            max_segment_steps = horizon or without
        if not max_segment_steps > 0:
            raise ValueError(f"max_segment_steps must be > 0, got {max_segment_steps}")
        if episode_steps is None:
            episode_steps = _time_limit(model) or 100
        if max_subgoals is None:
            max_subgoals = max(1, math.ceil(episode_steps / max_segment_steps) - 1)
        if not (is_whole_number(max_subgoals) and max_subgoals >= 1):
            raise ValueError(f"max_subgoals must be an integer >= 1, got {max_subgoals}")
        n_segments = max_subgoals + 1 if n_segments is None else n_segments
        segment_steps = (horizon or PAPER_SEGMENT_STEPS) if segment_steps is None else segment_steps
        if not (is_whole_number(n_segments) and n_segments >= 1):
            raise ValueError(f"n_segments (K) must be an integer >= 1, got {n_segments}")
        if not (is_whole_number(segment_steps) and segment_steps >= 1):
            raise ValueError(f"segment_steps (T) must be an integer >= 1, got {segment_steps}")
        if horizon is not None and segment_steps > horizon:
            raise ValueError(
                f"segment_steps (T={segment_steps}) exceeds the {horizon} steps "
                "the value function was trained for (TDM: max_tau + 1)"
            )
        obs_shape = self.observation_space["observation"].shape
        if subgoal_to_observation is None and obs_shape != goal_space.shape:
            raise ValueError(
                f"observation shape {obs_shape} differs from goal shape {goal_space.shape}: "
                "give subgoal_to_observation to turn sub-goals into observations"
            )
        self.model = model
        self.action_space: spaces.Space = model.action_space
        self.objective = objective
        self.planner = planner
        self.max_subgoals = int(max_subgoals)
        self.episode_steps = int(episode_steps)
        self.n_segments = int(n_segments)
        self.segment_steps = int(segment_steps)
        self.goal_dim = goal_space.shape[0]
        self.aggregate = aggregate
        self.prior_weight = prior_weight
        self.prior_mean = prior_mean
        self.prior_std = prior_std
        self.is_valid = is_valid
        self.project = project
        self.subgoal_to_observation = subgoal_to_observation
        self.reach_steps = float(reach_steps)
        self.max_segment_steps = float(max_segment_steps)
        self.budget_factor = float(budget_factor)
        self.avoid_failed = avoid_failed
        self.failed_region = float(failed_region)
        self.advance_distance = advance_distance
        self.adaptive_horizon = adaptive_horizon
        self.horizon_tolerance = horizon_tolerance
        self.policy_horizon = policy_horizon or "budget"
        if seen_states is None and (planner == "graph" or _has_filled_buffer(model)):
            seen_states = replay_buffer_states(model)  # raises for the graph when missing
        if goal_low is None and goal_high is None:
            # a projection or a given spread means a Gaussian start (a latent space)
            gaussian = project is not None or init_std is not None
            goal_low, goal_high = self._default_goal_bounds(
                goal_space, None if gaussian else seen_states
            )
        self.goal_low = None if goal_low is None else np.broadcast_to(goal_low, (self.goal_dim,))
        self.goal_high = None if goal_high is None else np.broadcast_to(goal_high, (self.goal_dim,))
        if init_std is None and self.goal_low is None:
            if planner == "cem" and project is None:
                raise ValueError(
                    f"the goal space {goal_space} is unbounded and there are no seen states "
                    "to take bounds from: give goal_low and goal_high (or init_std, the "
                    "spread of CEM's Gaussian around 0), or seen_states"
                )
            init_std = LATENT_INIT_STD
        default_population, default_iterations = DEFAULT_CEM[objective]
        self._cem_kwargs = dict(
            population_size=population_size or default_population,
            n_iterations=n_iterations or default_iterations,
            elite_fraction=elite_fraction,
            smoothing=smoothing,
        )
        for name, value in (("init_std", init_std), ("init_mean", init_mean)):
            size = np.size(value)
            if np.ndim(value) > 1 or size not in (1, self.goal_dim):
                raise ValueError(
                    f"{name} has {size} values for goals of {self.goal_dim} dimensions "
                    "(a VAE prior whose latent size does not match the policy's goals?)"
                )
        self._init_std = init_std
        self._init_mean = init_mean
        self._rng = np.random.default_rng(seed)
        self._cems: dict[int, CEM] = {}
        self._envs: list[_EnvPlanState] = []
        self._value_seconds = 0.0
        if keep_near_seen is None:
            # a projection is the latent space's own validity check (PTP)
            keep_near_seen = objective == "steps" and project is None
        self.support: SeenStates | None = None
        if (keep_near_seen or snap_to_seen) and planner == "cem":
            if seen_states is None:
                if snap_to_seen:
                    raise ValueError(
                        "snap_to_seen moves CEM's sub-goals onto seen states: the model has no "
                        "filled replay buffer, so give seen_states"
                    )
                warnings.warn(
                    "keep_near_seen: the model has no filled replay buffer and no seen_states "
                    "were given, so CEM's sub-goals may lie where the value was never trained",
                    stacklevel=2,
                )
            else:
                seen = np.asarray(seen_states["achieved_goal"], dtype=float)
                if project is not None:
                    seen = self._project(seen)
                self.support = SeenStates(seen, seed=int(self._rng.integers(2**63)))
        #: CEM's candidates are moved onto their nearest seen states
        self.snap_to_seen = self.support is not None and bool(snap_to_seen)
        self.cem_start = cem_start
        #: the points CEM's first sub-goals are drawn from (``cem_start="seen"``)
        self.cem_seeds: np.ndarray | None = None
        if cem_start == "seen":
            if seen_states is None:
                raise ValueError(
                    "cem_start='seen' draws CEM's first sub-goals from seen states: the model "
                    "has no filled replay buffer, so give seen_states"
                )
            seeds = np.unique(np.asarray(seen_states["achieved_goal"], dtype=float), axis=0)
            if len(seeds) > CEM_SEED_STATES:
                seeds = seeds[self._rng.choice(len(seeds), CEM_SEED_STATES, replace=False)]
            self.cem_seeds = seeds
        if reach_rule is None:
            by_graph = planner == "graph" and not self.value.has_horizon
            reach_rule = "stopped" if by_graph else "value"
        self.reach_rule = reach_rule
        if lead_distance is None:
            radius = self.value.success_radius if reach_rule == "stopped" else None
            lead_distance = LEAD_FACTOR * radius if radius else 0.0
        if not 0.0 <= lead_distance < math.inf:
            raise ValueError(f"lead_distance must be finite and >= 0, got {lead_distance}")
        if lead_distance and reach_rule != "stopped":
            raise ValueError(
                "lead_distance aims past sub-goals held by reach_rule='stopped', "
                f"not with reach_rule={reach_rule!r}"
            )
        self.lead_distance = float(lead_distance)
        if waypoint_steps is None:
            waypoint_steps = self.reach_steps if reach_rule == "stopped" else 0.0
        #: the graph over the seen states (``planner="graph"``, or ``cem_start="graph"``)
        self.graph: GraphSearch | None = None
        if planner == "graph" or cem_start == "graph":
            self.graph = GraphSearch(
                self._steps,
                seen_states,
                n_nodes=n_graph_nodes,
                max_edge_steps=self.max_segment_steps,
                waypoint_steps=waypoint_steps,
                is_valid=is_valid,
                project=None if project is None else self._project,
                subgoal_to_observation=None
                if subgoal_to_observation is None
                else self._as_observation,
                seed=int(self._rng.integers(2**63)),
            )
        #: the spread of CEM's first Gaussian round the graph's path (``cem_start="graph"``)
        self._graph_start_std = self.graph.node_spacing() if cem_start == "graph" else None
        #: the plans of each env's previous episode
        self.last_episode_plans: list[list[Plan]] = []
        #: totals over every plan made so far
        self.stats = PlanStats()

    @staticmethod
    def _default_goal_bounds(
        goal_space: spaces.Box, seen_states: dict[str, np.ndarray] | None
    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The goal space's bounds where finite, else the range of the seen goals."""
        if goal_space.is_bounded():
            return goal_space.low, goal_space.high
        if seen_states is None:
            return None, None
        seen = np.asarray(seen_states["achieved_goal"], dtype=float)
        seen = seen[np.isfinite(seen).all(axis=1)]
        if len(seen) == 0:
            return None, None
        low = np.where(np.isfinite(goal_space.low), goal_space.low, seen.min(axis=0))
        high = np.where(np.isfinite(goal_space.high), goal_space.high, seen.max(axis=0))
        return low, high

    # ------------------------------------------------------------------ planning
    def _cem(self, n_subgoals: int) -> CEM:
        if n_subgoals not in self._cems:

            def tile(x: float | np.ndarray | None) -> np.ndarray | None:
                return None if x is None else np.tile(np.broadcast_to(x, self.goal_dim), n_subgoals)

            self._cems[n_subgoals] = CEM(
                n_subgoals * self.goal_dim,
                low=tile(self.goal_low),
                high=tile(self.goal_high),
                prior_std=tile(self._init_std),
                prior_mean=tile(self._init_mean),
                seed=int(self._rng.integers(2**63)),
                **self._cem_kwargs,
            )
        return self._cems[n_subgoals]

    def _first_population(self, n_subgoals: int) -> np.ndarray | None:
        """CEM's first candidates for ``cem_start="seen"``: each sub-goal a seen state (CEM
        projects them as it does every candidate); None for a Gaussian start."""
        if self.cem_seeds is None:
            return None
        size = self._cem_kwargs["population_size"] * n_subgoals
        drawn = self.cem_seeds[self._rng.integers(len(self.cem_seeds), size=size)]
        return drawn.reshape(-1, n_subgoals * self.goal_dim)

    def _cem_transform(self, n_subgoals: int) -> Callable[[np.ndarray], np.ndarray] | None:
        """``project``, then ``snap_to_seen``, on CEM's flat candidates of ``n_subgoals``
        sub-goals; None where neither is on."""
        if self.project is None and not self.snap_to_seen:
            return None
        dim = n_subgoals * self.goal_dim

        def transform(candidates: np.ndarray) -> np.ndarray:
            points = candidates.reshape(-1, self.goal_dim)
            if self.project is not None:
                points = self._project(points)
            if self.snap_to_seen:
                points = self.support.nearest(points)
            return points.reshape(-1, dim)

        return transform

    def _project(self, points: np.ndarray) -> np.ndarray:
        """Apply ``project`` to ``(m, goal_dim)`` points, checking what it returns."""
        out = np.asarray(self.project(points))
        if out.shape != points.shape:
            raise ValueError(
                f"project must map sub-goals of shape {points.shape} to the same shape, "
                f"got {out.shape}"
            )
        return out

    def _as_observation(self, subgoals: np.ndarray) -> np.ndarray:
        if self.subgoal_to_observation is None:
            return subgoals
        return np.asarray(self.subgoal_to_observation(subgoals))

    def segment_values(
        self, observation: dict[str, np.ndarray], subgoals: np.ndarray
    ) -> np.ndarray:
        """Values of the segments start -> s_1 -> ... -> s_n -> goal of ``c`` candidate
        plans ``(c, n, goal_dim)`` from one env's ``observation``, in one batched call of
        the value function; shape ``(c, n + 1)``."""
        c, n = subgoals.shape[:2]
        flat = subgoals.reshape(c * n, self.goal_dim)
        start_obs = np.broadcast_to(
            observation["observation"], (c, 1, *observation["observation"].shape)
        )
        start_ag = np.broadcast_to(observation["achieved_goal"], (c, 1, self.goal_dim))
        sub_obs = self._as_observation(flat).reshape(c, n, *start_obs.shape[2:])
        goal = np.broadcast_to(observation["desired_goal"], (c, 1, self.goal_dim))
        values = self._values(
            np.concatenate([start_obs, sub_obs], axis=1).reshape(c * (n + 1), *start_obs.shape[2:]),
            np.concatenate([start_ag, subgoals], axis=1).reshape(c * (n + 1), self.goal_dim),
            np.concatenate([subgoals, goal], axis=1).reshape(c * (n + 1), self.goal_dim),
            self.segment_steps,
        )
        return values.reshape(c, n + 1)

    def _values(
        self,
        observation: np.ndarray,
        achieved_goal: np.ndarray,
        desired_goal: np.ndarray,
        horizon: int | np.ndarray,
    ) -> np.ndarray:
        """The value function on ``m`` rows, checked to return one value per row."""
        started = time.perf_counter()
        values = self.value.values(observation, achieved_goal, desired_goal, horizon)
        self._value_seconds += time.perf_counter() - started
        if np.shape(values) != (len(observation),):
            raise ValueError(
                f"the value function returned shape {np.shape(values)}, "
                f"expected ({len(observation)},)"
            )
        return values

    def _steps(
        self, observation: np.ndarray, achieved_goal: np.ndarray, desired_goal: np.ndarray
    ) -> np.ndarray:
        """The policy's steps on ``m`` rows (``ValueAdapter.steps``), checked, timed, and
        capped at :data:`UNREACHABLE_STEPS` so that plans never reaching still rank."""
        started = time.perf_counter()
        steps = np.asarray(self.value.steps(observation, achieved_goal, desired_goal), float)
        self._value_seconds += time.perf_counter() - started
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

    def prefix_steps(
        self,
        observation: dict[str, np.ndarray],
        subgoals: np.ndarray,
        failures: list[tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> np.ndarray:
        """Total steps of the plans made of each candidate's first ``k = 0 .. n`` sub-goals
        (:func:`plan_steps`), for ``c`` candidates ``(c, n, goal_dim)`` from one env's
        ``observation``, in one batched call; shape ``(c, n + 1)``. A last segment (to the
        goal) that repeats one of the ``failures`` counts as never reaching."""
        c, n = subgoals.shape[:2]
        obs = observation["observation"]
        flat = subgoals.reshape(c * n, self.goal_dim)
        sub_obs = self._as_observation(flat).reshape(c, n, *obs.shape)
        from_obs = np.concatenate([np.broadcast_to(obs, (c, 1, *obs.shape)), sub_obs[:, :-1]], 1)
        start_goal = np.broadcast_to(observation["achieved_goal"], (c, 1, self.goal_dim))
        from_goal = np.concatenate([start_goal, subgoals[:, :-1]], axis=1)
        goal = np.broadcast_to(observation["desired_goal"], (c * n + 1, self.goal_dim))
        steps = self._steps(
            np.concatenate(
                [from_obs.reshape(c * n, *obs.shape), sub_obs.reshape(-1, *obs.shape), obs[None]]
            ),
            np.concatenate([from_goal.reshape(c * n, self.goal_dim), flat, start_goal[0]]),
            np.concatenate([flat, goal]),
        )
        cost = self._cost(steps)
        chain = cost[: c * n].reshape(c, n)
        to_goal = np.concatenate(
            [np.full((c, 1), cost[-1]), cost[c * n : 2 * c * n].reshape(c, n)], axis=1
        )
        if failures:
            last_starts = np.concatenate([start_goal, subgoals], axis=1).reshape(-1, self.goal_dim)
            goals = np.broadcast_to(observation["desired_goal"], last_starts.shape)
            repeated = self._repeats(failures, last_starts, goals)
            to_goal = np.where(repeated.reshape(c, n + 1), UNREACHABLE_STEPS, to_goal)
        return plan_steps(chain, to_goal)

    def _repeats(
        self,
        failures: list[tuple[np.ndarray, np.ndarray]],
        sources: np.ndarray,
        targets: np.ndarray,
    ) -> np.ndarray:
        """:func:`repeats_failure` with this wrapper's ``failed_region``."""
        return repeats_failure(failures, sources, targets, self.failed_region)

    def _cost(self, steps: np.ndarray) -> np.ndarray:
        """Steps as plans are ranked by: those beyond ``max_segment_steps`` count
        :data:`UNVOUCHED_FACTOR` times."""
        longest = self.max_segment_steps
        return np.where(steps > longest, longest + UNVOUCHED_FACTOR * (steps - longest), steps)

    def _subgoal_validity(
        self,
        n_subgoals: int,
        start: np.ndarray | None = None,
        failures: list[tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> Callable[[np.ndarray], np.ndarray] | None:
        """``is_valid`` and the seen-state support per sub-goal of CEM's flat candidates,
        ``(c, n_subgoals)``, and, with ``failures``, that the segment ending at each
        sub-goal (the first from ``start``) repeats none (:func:`repeats_failure`); CEM
        redraws the invalid sub-goals alone (the same distribution as redrawing whole
        candidates, since the sub-goals are drawn independently, with fewer draws). None:
        nothing to check."""
        support = None if self.snap_to_seen else self.support  # moved sub-goals are seen
        checks = [check for check in (self.is_valid, support) if check is not None]
        if not checks and not failures:
            return None

        def is_valid(candidates: np.ndarray) -> np.ndarray:
            points = candidates.reshape(len(candidates), n_subgoals, self.goal_dim)
            valid = np.ones(points.shape[:2], dtype=bool)
            for check in checks:
                valid &= np.asarray(check(points), dtype=bool).reshape(valid.shape)
            if failures:
                first = np.broadcast_to(start, (len(points), 1, self.goal_dim))
                sources = np.concatenate([first, points[:, :-1]], axis=1)
                flat = (-1, self.goal_dim)
                repeated = self._repeats(failures, sources.reshape(flat), points.reshape(flat))
                valid &= ~repeated.reshape(valid.shape)
            return valid

        return is_valid

    def _failure_cut(
        self, failures: list[tuple[np.ndarray, np.ndarray]] | None
    ) -> Callable[[np.ndarray, np.ndarray], np.ndarray] | None:
        """The graph's cut of the segments that repeat ``failures`` (None: none failed)."""
        return functools.partial(self._repeats, failures) if failures else None

    def graph_start(
        self,
        observation: dict[str, np.ndarray],
        direct_steps: float,
        failures: list[tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> np.ndarray:
        """CEM's warm start for ``cem_start="graph"``: the graph's shortest path from one
        env's ``observation`` (``(m, goal_dim)``; empty where going straight is faster),
        thinned to ``max_subgoals`` evenly spaced waypoints (the last kept) where longer."""
        path = self.graph.search(observation, direct_steps, self._failure_cut(failures))[0]
        if len(path) > self.max_subgoals:
            spacing = len(path) / self.max_subgoals
            keep = len(path) - 1 - np.arange(self.max_subgoals) * spacing
            path = path[np.round(keep).astype(int)[::-1]]
        return path

    def _cem_subgoals(
        self,
        observation: dict[str, np.ndarray],
        warm_start: np.ndarray | None,
        failures: list[tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> np.ndarray | None:
        """The best ``max_subgoals`` sub-goals by CEM on the step objective (each
        candidate scored by its fastest prefix plan), repeating none of the ``failures``;
        None if CEM found no candidate whose sub-goals are all valid."""
        n = self.max_subgoals
        shape, dim = (n, self.goal_dim), n * self.goal_dim
        if warm_start is not None:
            padding = np.broadcast_to(observation["desired_goal"], shape)
            warm_start = np.concatenate([warm_start, padding])[:n].reshape(dim)
        try:
            result = self._cem(n).optimize(
                lambda x: (
                    -self.prefix_steps(observation, x.reshape(len(x), *shape), failures).min(1)
                ),
                init_mean=warm_start,
                init_std=self._graph_start_std if self.cem_start == "graph" else None,
                transform=self._cem_transform(n),
                is_valid=self._subgoal_validity(n, observation["achieved_goal"], failures),
                init_population=self._first_population(n),
            )
        except RuntimeError:  # no valid candidate in any iteration
            return None
        return result.solution.reshape(shape)

    def plan_by_steps(
        self,
        observation: dict[str, np.ndarray],
        warm_start: np.ndarray | None = None,
        step: int = 0,
        failures: list[tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> Plan:
        """The fastest plan by the policy's own step counts from one env's ``observation``
        (unbatched): CEM's best prefix of ``max_subgoals`` sub-goals, or the graph's
        shortest path; the direct plan whenever nothing is expected to be faster.

        :param warm_start: ``(m, goal_dim)`` sub-goals of the previous plan (CEM only)
        :param failures: ``(where, subgoal)`` of segments that overran their budgets: the
            plan repeats none of them (:func:`repeats_failure`)
        """
        started = time.perf_counter()
        self._value_seconds = 0.0
        single = {key: observation[key][None] for key in GOAL_KEYS}
        direct_steps = self._steps(
            single["observation"], single["achieved_goal"], single["desired_goal"]
        )
        direct = float(self._cost(direct_steps)[0])
        start, goal = single["achieved_goal"], single["desired_goal"]
        direct_failed = bool(failures) and bool(self._repeats(failures, start, goal)[0])
        if direct_failed:  # still the fallback when every other plan repeats a failure
            direct = UNREACHABLE_STEPS
        if self.planner == "graph":
            subgoals, _, reason = self.graph.search(
                observation, direct, self._failure_cut(failures)
            )
        else:
            if self.cem_start == "graph":
                warm_start = self.graph_start(observation, direct, failures)
            best = self._cem_subgoals(observation, warm_start, failures)
            if best is None:
                subgoals = np.empty((0, self.goal_dim))
                reason = "direct: CEM found no candidate with valid sub-goals"
            else:
                totals = self.prefix_steps(observation, best[None], failures)[0]
                k = int(np.argmin(totals))  # the fewest sub-goals among equally fast plans
                subgoals = best[:k]
                reason = (
                    f"{k} sub-goals: {totals[k]:.1f} steps against {direct:.1f} going straight"
                    if k
                    else f"direct: {direct:.1f} steps, no plan with sub-goals expected faster"
                )
        segment_steps = self.chain_steps(observation, subgoals)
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
            value_seconds=self._value_seconds,
            segment_steps=segment_steps,
            direct_steps=float(direct_steps[0]),
            reason=reason,
        )
        if not np.isfinite(plan.subgoals).all():
            raise FloatingPointError(f"the plan contains NaN or inf: {plan.subgoals.tolist()}")
        return plan

    def chain_steps(self, observation: dict[str, np.ndarray], subgoals: np.ndarray) -> np.ndarray:
        """Steps expected for each segment of the chain start -> ``s_1`` -> ... -> ``s_n``
        -> goal from one env's ``observation``, shape ``(n + 1,)``."""
        n = len(subgoals)
        obs = observation["observation"]
        sub_obs = self._as_observation(subgoals).reshape(n, *obs.shape)
        return self._steps(
            np.concatenate([obs[None], sub_obs]),
            np.concatenate([observation["achieved_goal"][None], subgoals]),
            np.concatenate([subgoals, observation["desired_goal"][None]]),
        )

    def _score(self, observation: dict[str, np.ndarray], subgoals: np.ndarray) -> np.ndarray:
        return planning_objective(
            self.segment_values(observation, subgoals),
            self.aggregate,
            subgoals,
            self.prior_weight,
            self.prior_mean,
            self.prior_std,
        )

    def plan(
        self,
        observation: dict[str, np.ndarray],
        n_subgoals: int,
        warm_start: np.ndarray | None = None,
        step: int = 0,
    ) -> Plan:
        """Choose ``n_subgoals`` sub-goals from one env's ``observation`` (unbatched) to
        its ``desired_goal`` by CEM on Eq. 3, warm-started from ``warm_start``
        ``(n_subgoals, goal_dim)`` when given.

        :raises FloatingPointError: if the plan or its values contain NaN
        """
        started = time.perf_counter()
        self._value_seconds = 0.0
        shape = (n_subgoals, self.goal_dim)
        if n_subgoals == 0:
            subgoals = np.zeros(shape)
        else:
            dim = n_subgoals * self.goal_dim
            result = self._cem(n_subgoals).optimize(
                lambda x: self._score(observation, x.reshape(len(x), *shape)),
                init_mean=None if warm_start is None else np.asarray(warm_start).reshape(dim),
                transform=self._cem_transform(n_subgoals),
                is_valid=self._subgoal_validity(n_subgoals),
                init_population=self._first_population(n_subgoals),
            )
            subgoals = result.solution.reshape(shape)
        values = self.segment_values(observation, subgoals[None])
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
            subgoals=subgoals,
            segment_values=values[0],
            objective=float(objective[0]),
            seconds=time.perf_counter() - started,
            value_seconds=self._value_seconds,
            reason=f"Eq. 3 ({self.aggregate}) over {n_subgoals} sub-goals",
        )
        if not (np.isfinite(plan.subgoals).all() and np.isfinite(plan.segment_values).all()):
            raise FloatingPointError(
                f"the plan contains NaN or inf (sub-goals {plan.subgoals.tolist()}, values "
                f"{plan.segment_values.tolist()}): is the value function broken?"
            )
        return plan

    # --------------------------------------------------------------- SB3 interface
    @property
    def episode_plans(self) -> list[list[Plan]]:
        """The plans of each env's current episode (until the next ``predict`` after an
        episode's end: that episode's plans)."""
        return [env.plans for env in self._envs]

    def reset(self) -> None:
        """Forget every env's plan (the next ``predict`` plans afresh)."""
        self._envs = []
        self.last_episode_plans = []

    def _check_observation(self, observation: Any) -> tuple[dict[str, np.ndarray], bool]:
        """The observation as a batch of envs, and whether it was batched."""
        if not isinstance(observation, dict) or not set(GOAL_KEYS) <= set(observation):
            raise ValueError(f"the observation must be a dict with keys {GOAL_KEYS}")
        obs = {key: np.asarray(value) for key, value in observation.items()}
        goal_shape = (self.goal_dim,)
        batched = obs["desired_goal"].ndim == 2
        if not batched:
            obs = {key: value[None] for key, value in obs.items()}
        for key in ("desired_goal", "achieved_goal"):
            if obs[key].ndim != 2 or obs[key].shape[1:] != goal_shape:
                raise ValueError(
                    f"{key} must have shape {goal_shape} or (n_envs, {self.goal_dim}), got "
                    f"{np.shape(observation[key])}"
                )
        return obs, batched

    def _replan(self, env: _EnvPlanState, observation: dict[str, np.ndarray], n: int) -> None:
        warm = None if env.subgoals is None or n == 0 else env.subgoals[-n:]
        plan = self.plan(observation, n, warm_start=warm, step=env.episode_step)
        env.plans.append(plan)
        self.stats.record(plan)
        env.subgoals = plan.subgoals
        env.steps_left = self.segment_steps

    def _reached(self, env: _EnvPlanState, achieved_goal: np.ndarray) -> bool:
        """Whether ``advance_distance`` ends the segment of ``env`` early."""
        if self.advance_distance is None or not len(env.subgoals):
            return False
        return bool(np.linalg.norm(achieved_goal - env.subgoals[0]) < self.advance_distance)

    def _horizon_needed(
        self, observation: dict[str, np.ndarray], target: np.ndarray, steps_left: int
    ) -> int:
        """:func:`steps_needed` to reach ``target`` from one env's ``observation``."""
        obs = observation["observation"]
        values = self._values(
            np.broadcast_to(obs, (steps_left, *obs.shape)),
            np.broadcast_to(observation["achieved_goal"], (steps_left, self.goal_dim)),
            np.broadcast_to(target, (steps_left, self.goal_dim)),
            np.arange(1, steps_left + 1),
        )
        return steps_needed(values, self.horizon_tolerance)

    def _pursuit(
        self, env: _EnvPlanState, observation: dict[str, np.ndarray]
    ) -> tuple[np.ndarray, int]:
        """The target of ``env``'s policy and the steps it is told it has; with
        ``adaptive_horizon``, a reached sub-goal ends its segment first (on the segment's
        last step it ends anyway, at the next one)."""
        while True:
            target = env.subgoals[0] if len(env.subgoals) else env.goal
            if not self.adaptive_horizon:
                return target, env.steps_left
            needed = self._horizon_needed(observation, target, env.steps_left)
            if needed > 1 or env.steps_left == 1 or not len(env.subgoals):
                return target, needed
            self._replan(env, observation, len(env.subgoals) - 1)

    def _replan_by_steps(
        self, env: _EnvPlanState, observation: dict[str, np.ndarray], passed: bool = False
    ) -> None:
        """Plan anew, warm-started from the sub-goals still ahead (after the first one if
        it was ``passed``: reached, or failed)."""
        ahead = None if env.subgoals is None else env.subgoals[int(passed) :]
        warm = None if ahead is None or not len(ahead) else ahead
        plan = self.plan_by_steps(
            observation, warm_start=warm, step=env.episode_step, failures=env.failures
        )
        env.plans.append(plan)
        self.stats.record(plan)
        env.subgoals = plan.subgoals
        env.steps_left = self._budget(plan.segment_steps[0])
        env.segment_start, env.segment_steps = plan.start, float(plan.segment_steps[0])

    def _budget(self, steps: float) -> int:
        """Steps a segment expected to take ``steps`` may run before the plan is redone."""
        return math.ceil(self.budget_factor * min(steps, self.max_segment_steps)) + 1

    def _target_steps(
        self, env: _EnvPlanState, observation: dict[str, np.ndarray]
    ) -> tuple[np.ndarray, float]:
        target = env.subgoals[0] if len(env.subgoals) else env.goal
        steps = self._steps(
            observation["observation"][None], observation["achieved_goal"][None], target[None]
        )
        return target, float(steps[0])

    def _counts_as_reached(
        self, env: _EnvPlanState, achieved_goal: np.ndarray, steps: float
    ) -> bool:
        """Whether ``env``'s current target, ``steps`` away by the value, counts as reached
        from ``achieved_goal``: within ``reach_steps`` (with ``reach_rule="stopped"``: and
        no longer closing in on it), unless leaving that sub-goal for the target after it
        would repeat a segment that failed (:func:`repeats_failure`).

        Then the sub-goal is pursued although its value calls it reached: that value is
        the kind that was wrong here (a value that calls a point around a corner one step
        away, the policy pressing into the wall), and passing it would aim the policy at
        the target it already failed to reach from here.
        """
        if steps > self.reach_steps:
            return False
        closing = self.reach_rule == "stopped" and len(env.subgoals) > 0
        if closing and not self._stopped_closing(env, achieved_goal):
            return False
        if not (self.avoid_failed and env.failures and len(env.subgoals)):
            return True
        following = env.subgoals[1] if len(env.subgoals) > 1 else env.goal
        return not self._repeats(env.failures, achieved_goal[None], following[None])[0]

    @staticmethod
    def _stopped_closing(env: _EnvPlanState, achieved_goal: np.ndarray) -> bool:
        """Whether the policy no longer gets closer to its sub-goal: it is within the
        length of its last step of it, or it pursued it last step and gained less than
        :data:`CLOSING_FRACTION` of the distance."""
        if env.last_achieved is None:
            return True
        distance = float(np.linalg.norm(achieved_goal - env.subgoals[0]))
        if distance <= float(np.linalg.norm(achieved_goal - env.last_achieved)):
            return True
        if env.last_target is None or not np.array_equal(env.last_target, env.subgoals[0]):
            return False  # not pursued last step
        before = float(np.linalg.norm(env.last_achieved - env.last_target))
        return distance >= (1 - CLOSING_FRACTION) * before

    def _pursuit_by_steps(
        self, env: _EnvPlanState, observation: dict[str, np.ndarray], planned: bool
    ) -> tuple[np.ndarray, int]:
        """The target of ``env``'s policy and the steps it is told (``"steps"``): a reached
        sub-goal, or a segment over its budget, redoes the plan (unless just made); sub-goals
        the state has already reached are skipped."""
        achieved = np.array(observation["achieved_goal"], dtype=float)
        target, steps = self._target_steps(env, observation)
        reached = self._counts_as_reached(env, achieved, steps)
        overran = env.steps_left <= 0 and not reached
        if not planned and ((len(env.subgoals) and reached) or overran):
            # going straight is the policy alone: it counts as failed only if it got nowhere
            got_nowhere = steps > STUCK_FRACTION * env.segment_steps
            failed = overran and self.avoid_failed and (len(env.subgoals) > 0 or got_nowhere)
            if failed:  # from where the segment began, and from where it got stuck
                env.failures += [(env.segment_start, target), (achieved, target)]
            self._replan_by_steps(env, observation, reached or failed)
            target, steps = self._target_steps(env, observation)
        while len(env.subgoals) and self._counts_as_reached(env, achieved, steps):
            env.subgoals = env.subgoals[1:]
            target, steps = self._target_steps(env, observation)
            env.steps_left = self._budget(steps)
            env.segment_start, env.segment_steps = achieved, steps
        told = env.steps_left if self.policy_horizon == "budget" else math.ceil(steps)
        env.last_achieved, env.last_target = achieved, target.copy()
        if self.lead_distance and len(env.subgoals) and steps <= self.reach_steps:
            target = self.lead(achieved, target)  # held although the value calls it reached
        return target, max(min(told, self.value.max_horizon or self.episode_steps), 1)

    def lead(self, achieved_goal: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
        """Where the policy is aimed at a ``subgoal`` nearer than ``lead_distance`` that its
        value calls reached: that far along the ray from ``achieved_goal`` through it, so
        that a policy which treats every target within its reward's threshold as done keeps
        moving, through the sub-goal; the sub-goal itself where it is farther.

        The aim is a direction, not a sub-goal: it is neither clipped to the goal bounds
        nor checked by ``is_valid`` (it may lie outside the arena or in a wall; the policy
        heads for it and the sub-goal on its way was checked). Clipping turned it off the
        ray at the arena's edge (graph around TD3+HER 40k seed 1, long family: 75% against
        88% on 40 episodes)."""
        offset = subgoal - achieved_goal
        distance = float(np.linalg.norm(offset))
        if distance == 0.0 or distance >= self.lead_distance:
            return subgoal
        return achieved_goal + offset * (self.lead_distance / distance)

    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Action of the low-level policy for the current sub-goal of each env, planning
        first where an episode starts (``episode_start``, or a new goal) or a segment ends.

        :return: the actions and ``state`` (unchanged: the planning state lives here)
        """
        obs, batched = self._check_observation(observation)
        n_envs = len(obs["desired_goal"])
        if len(self._envs) != n_envs:
            self._envs = [_EnvPlanState() for _ in range(n_envs)]
            self.last_episode_plans = [[] for _ in range(n_envs)]
        starts = np.zeros(n_envs, bool) if episode_start is None else np.asarray(episode_start)
        targets = np.empty((n_envs, self.goal_dim))
        steps_left = np.empty(n_envs, dtype=np.int64)
        for i, env in enumerate(self._envs):
            env_obs = {key: value[i] for key, value in obs.items()}
            new_goal = env.goal is None or not np.array_equal(env.goal, env_obs["desired_goal"])
            new_episode = bool(starts[i] or new_goal)
            if new_episode:
                if env.plans:
                    self.last_episode_plans[i] = env.plans
                env = self._envs[i] = _EnvPlanState(goal=env_obs["desired_goal"].copy())
            if self.objective == "steps":
                if new_episode:
                    self._replan_by_steps(env, env_obs)
                targets[i], steps_left[i] = self._pursuit_by_steps(env, env_obs, new_episode)
                env.steps_left -= 1
                env.episode_step += 1
                continue
            if new_episode:
                self._replan(env, env_obs, self.n_segments - 1)
            elif env.steps_left == 0 or self._reached(env, env_obs["achieved_goal"]):
                if len(env.subgoals):
                    self._replan(env, env_obs, len(env.subgoals) - 1)
                else:
                    env.steps_left = self.segment_steps
            targets[i], steps_left[i] = self._pursuit(env, env_obs)
            env.steps_left -= 1
            env.episode_step += 1
        policy_obs = self.value.policy_observation(obs, targets, steps_left)
        actions, _ = self.model.predict(policy_obs, deterministic=deterministic)
        return (actions if batched else actions[0]), state
