"""``PlanningWrapper``: sub-goal planning (paper Section 3, Eq. 3) around a goal-conditioned
SB3 model, behaving like an SB3 model (``predict``) so ``evaluate_policy`` works unchanged.

An episode is split into ``n_segments`` (K) segments of ``segment_steps`` (T) steps. At
the start, CEM chooses K - 1 sub-goals maximizing Eq. 3; the low-level policy pursues
the first sub-goal for T steps (a TDM is told the steps left), then the plan is redone
from the state reached, with one sub-goal fewer, warm-started from the remaining ones.
After the last sub-goal the policy pursues the episode's goal. With
``adaptive_horizon`` the policy is told the steps the value function expects it to
need instead, and a segment ends as soon as its sub-goal is reached.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_ptp.planning.cem import CEM
from sb3_ptp.planning.values import (
    GOAL_KEYS,
    FunctionValue,
    ValueAdapter,
    ValueFunction,
    check_goal_conditioned,
    make_value_adapter,
)

PointFunction = Callable[[np.ndarray], np.ndarray]
AGGREGATES = ("sum", "min")


def steps_needed(values: np.ndarray, tolerance: float) -> int:
    """Fewest steps ``h`` that do (almost) as well as all of them: the smallest ``h`` with
    ``V(s, g, h) >= V(s, g, n) - tolerance``, from ``values`` = ``V(s, g, h)`` for
    ``h = 1 .. n``.

    A TDM is trained to be at its goal when its horizon runs out, not before: told the
    ``n`` steps left of a segment, it takes all of them. Told ``steps_needed`` (recomputed
    every step) it goes straight to the sub-goal.
    """
    good = np.asarray(values) >= values[-1] - tolerance
    return int(np.argmax(good)) + 1


def planning_objective(
    segment_values: np.ndarray,
    aggregate: str = "sum",
    subgoals: np.ndarray | None = None,
    prior_weight: float = 0.0,
    prior_mean: float | np.ndarray = 0.0,
    prior_std: float | np.ndarray = 1.0,
) -> np.ndarray:
    """Score of candidate plans from their segment values (paper Eq. 3).

    ``"sum"`` is Eq. 3: ``V(s, s_T, T) + sum_k V(s_kT, s_(k+1)T, T) + V(s_(K-1)T, g, T)``;
    ``"min"`` scores a plan by its worst segment (the reference code's variant). With
    ``prior_weight > 0`` the Gaussian log-density of the sub-goals (up to a constant)
    is added, ``-prior_weight / 2 * sum(((s_k - mean) / std)^2)`` (the reference code's
    latent prior term).

    :param segment_values: ``(n, K)`` values of each candidate's K segments
    :param aggregate: ``"sum"`` or ``"min"``
    :param subgoals: ``(n, K - 1, goal_dim)`` sub-goals (needed for the prior term)
    :param prior_weight: weight of the prior term
    :param prior_mean: mean of the prior
    :param prior_std: standard deviation of the prior
    :return: ``(n,)`` objective values
    """
    if aggregate == "sum":
        score = segment_values.sum(axis=1)
    elif aggregate == "min":
        score = segment_values.min(axis=1)
    else:
        raise ValueError(f"aggregate must be one of {AGGREGATES}, got {aggregate!r}")
    if prior_weight:
        if subgoals is None:
            raise ValueError("the prior term needs the sub-goals")
        z = (subgoals - prior_mean) / prior_std
        score = score - 0.5 * prior_weight * (z * z).sum(axis=(1, 2))
    return score


@dataclass
class Plan:
    """One (re)planning: what CEM chose and what the value function thought of it.

    :param step: episode step at which the plan was made
    :param start: achieved goal at that step
    :param goal: the episode's goal
    :param subgoals: ``(n, goal_dim)`` remaining sub-goals, in order
    :param segment_values: ``(n + 1,)`` value of each segment, ``V(start, s_1, T)`` first
    :param objective: the planning objective of the plan
    :param seconds: wall-clock time spent planning
    """

    step: int
    start: np.ndarray
    goal: np.ndarray
    subgoals: np.ndarray
    segment_values: np.ndarray
    objective: float
    seconds: float


@dataclass
class _EnvPlanState:
    """Planning state of one env of a VecEnv."""

    goal: np.ndarray | None = None
    subgoals: np.ndarray | None = None
    steps_left: int = 0
    episode_step: int = 0
    plans: list[Plan] = field(default_factory=list)


class PlanningWrapper:
    """Plan sub-goals with CEM for a goal-conditioned SB3 model (Planning TDM, Eq. 3).

    :param model: the trained goal-conditioned model (``sb3_ptp.TDM``, or TD3, DDPG or
        SAC trained with HER); only its ``predict`` and ``observation_space`` are used
        when ``value_fn`` is given
    :param n_segments: K, the number of segments; K - 1 sub-goals are planned
    :param segment_steps: T, the steps of each segment
    :param value_fn: value ``V(s, g, T)``: a ``ValueAdapter``, or a function
        ``fn(observation, achieved_goal, desired_goal, horizon) -> (n,)`` on numpy
        batches; default: derived from ``model`` (``make_value_adapter``)
    :param aggregate: ``"sum"`` (Eq. 3) or ``"min"`` (worst segment)
    :param prior_weight: weight of the Gaussian prior term on the sub-goals (0: off)
    :param prior_mean: mean of the prior term
    :param prior_std: standard deviation of the prior term
    :param population_size: CEM candidates per iteration
    :param n_iterations: CEM iterations per planning
    :param elite_fraction: CEM elite fraction
    :param smoothing: CEM smoothing of the distribution updates
    :param init_std: spread of CEM's Gaussian (warm starts, and the first population
        when the goal space is unbounded); default: a quarter of the bounds' width, or
        1.5 without bounds
    :param goal_low: lower bounds of the sub-goal space (default: the model's
        ``desired_goal`` space bounds, when finite)
    :param goal_high: upper bounds of the sub-goal space
    :param is_valid: validity of sub-goals, ``points (..., goal_dim) -> bool (...)``;
        candidates with an invalid sub-goal are rejected (the paper's state penalty)
    :param project: projection ``points (m, goal_dim) -> (m, goal_dim)``, applied to
        every candidate sub-goal before it is scored (paper Section 4; the chosen
        sub-goals are thereby projected too)
    :param subgoal_to_observation: the policy observation of a state whose achieved goal
        is a sub-goal, ``(m, goal_dim) -> (m, *obs_shape)``; default identity, which
        needs observation and goal of the same shape
    :param advance_distance: if given, a segment also ends (and the plan is redone) as
        soon as the achieved goal is within this distance of the current sub-goal; None
        (default) keeps every segment T steps long, as the paper and reference code did
    :param adaptive_horizon: tell the policy, at every step, the steps it needs to reach
        its target by the value function (:func:`steps_needed`) instead of the steps left
        in the segment, and end a segment (redoing the plan) when that is a single step.
        Needs a value that depends on the horizon (TDM, or a ``value_fn`` that uses its
        ``horizon`` argument). Off by default (the paper's fixed segments); shortens
        episodes (``docs/planning.md``)
    :param horizon_tolerance: the value a shorter horizon may lose in :func:`steps_needed`,
        in the value's units (for a vectorized TDM: summed distances; 0.2 suits the
        pointmass, 0.25 units per step; scale it with the task's distances)
    :param seed: seed of the planner's random generator
    """

    def __init__(
        self,
        model: Any,
        n_segments: int = 4,
        segment_steps: int = 25,
        value_fn: ValueAdapter | ValueFunction | None = None,
        aggregate: str = "sum",
        prior_weight: float = 0.0,
        prior_mean: float | np.ndarray = 0.0,
        prior_std: float | np.ndarray = 1.0,
        population_size: int = 1000,
        n_iterations: int = 15,
        elite_fraction: float = 0.05,
        smoothing: float = 0.0,
        init_std: float | np.ndarray | None = None,
        goal_low: float | np.ndarray | None = None,
        goal_high: float | np.ndarray | None = None,
        is_valid: PointFunction | None = None,
        project: PointFunction | None = None,
        subgoal_to_observation: PointFunction | None = None,
        advance_distance: float | None = None,
        adaptive_horizon: bool = False,
        horizon_tolerance: float = 0.2,
        seed: int | None = None,
    ) -> None:
        if int(n_segments) != n_segments or n_segments < 1:
            raise ValueError(f"n_segments (K) must be an integer >= 1, got {n_segments}")
        if int(segment_steps) != segment_steps or segment_steps < 1:
            raise ValueError(f"segment_steps (T) must be an integer >= 1, got {segment_steps}")
        if aggregate not in AGGREGATES:
            raise ValueError(f"aggregate must be one of {AGGREGATES}, got {aggregate!r}")
        self.observation_space = check_goal_conditioned(model.observation_space)
        goal_space = self.observation_space["desired_goal"]
        if len(goal_space.shape) != 1:
            raise TypeError(f"the goal space must be 1-D, got shape {goal_space.shape}")
        if isinstance(value_fn, ValueAdapter):
            self.value = value_fn
        elif callable(value_fn):
            self.value = FunctionValue(value_fn, self.observation_space)
        elif value_fn is None:
            self.value = make_value_adapter(model)
        else:
            raise TypeError(f"value_fn must be a ValueAdapter or a callable, got {value_fn!r}")
        if adaptive_horizon and not self.value.has_horizon:
            raise ValueError(
                f"adaptive_horizon needs a value function with a horizon (TDM); "
                f"{type(self.value).__name__} has none"
            )
        if not horizon_tolerance >= 0:
            raise ValueError(f"horizon_tolerance must be >= 0, got {horizon_tolerance}")
        if self.value.max_horizon is not None and segment_steps > self.value.max_horizon:
            raise ValueError(
                f"segment_steps (T={segment_steps}) exceeds the {self.value.max_horizon} steps "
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
        self.advance_distance = advance_distance
        self.adaptive_horizon = adaptive_horizon
        self.horizon_tolerance = horizon_tolerance
        if goal_low is None and goal_high is None and goal_space.is_bounded():
            goal_low, goal_high = goal_space.low, goal_space.high
        self.goal_low = None if goal_low is None else np.broadcast_to(goal_low, (self.goal_dim,))
        self.goal_high = None if goal_high is None else np.broadcast_to(goal_high, (self.goal_dim,))
        if init_std is None and self.goal_low is None:
            init_std = 1.5
        self._cem_kwargs = dict(
            population_size=population_size,
            n_iterations=n_iterations,
            elite_fraction=elite_fraction,
            smoothing=smoothing,
        )
        self._init_std = init_std
        self._rng = np.random.default_rng(seed)
        self._cems: dict[int, CEM] = {}
        self._envs: list[_EnvPlanState] = []
        #: the plans of each env's previous episode
        self.last_episode_plans: list[list[Plan]] = []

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
                seed=int(self._rng.integers(2**63)),
                **self._cem_kwargs,
            )
        return self._cems[n_subgoals]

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
        values = self.value.values(observation, achieved_goal, desired_goal, horizon)
        if np.shape(values) != (len(observation),):
            raise ValueError(
                f"the value function returned shape {np.shape(values)}, "
                f"expected ({len(observation)},)"
            )
        return values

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
        shape = (n_subgoals, self.goal_dim)
        if n_subgoals == 0:
            subgoals = np.zeros(shape)
        else:
            dim = n_subgoals * self.goal_dim

            def transform(candidates: np.ndarray) -> np.ndarray:
                return self._project(candidates.reshape(-1, self.goal_dim)).reshape(-1, dim)

            def is_valid(candidates: np.ndarray) -> np.ndarray:
                points = candidates.reshape(len(candidates), n_subgoals, self.goal_dim)
                return np.asarray(self.is_valid(points), dtype=bool).all(axis=1)

            result = self._cem(n_subgoals).optimize(
                lambda x: self._score(observation, x.reshape(len(x), *shape)),
                init_mean=None if warm_start is None else np.asarray(warm_start).reshape(dim),
                transform=None if self.project is None else transform,
                is_valid=None if self.is_valid is None else is_valid,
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
            if starts[i] or new_goal:
                if env.plans:
                    self.last_episode_plans[i] = env.plans
                env = self._envs[i] = _EnvPlanState(goal=env_obs["desired_goal"].copy())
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
