"""Value adapters: ``V(s, g, T)`` for the planner (paper Eq. 3) from a goal-conditioned model.

An adapter answers three questions for ``PlanningWrapper``: how much value a batch of
(state, goal) pairs has with ``T`` steps to go (``values``), how many steps its policy
needs from each state to each goal (``steps``: the one unit every model shares, so the
planner treats all of them alike), and what observation the low-level policy should get
to pursue a sub-goal with a given number of steps left.

- TDM: ``V(s, g, tau) = model.value(s, g, tau)`` (summed over goal dimensions when the
  critic is vectorized), the policy is told the steps left (``tau``), and the steps it
  needs are the smallest horizon whose value is within a tolerance of the full one
  (:func:`tdm_steps`).
- TD3 / DDPG / SAC trained with HER: ``V(s, g) = min_k Q_k(s, pi(s, g), g)``;
  these values have no horizon, so ``T`` is ignored; with a sparse reward of two levels
  (read as ``-1 / 0``) the steps invert the discounted sum of ``-1`` rewards
  (:func:`sparse_reward_steps`).
- Any callable ``fn(observation, achieved_goal, desired_goal, horizon) -> values``
  (e.g. an oracle) through ``FunctionValue``, with an optional ``steps_fn``.
"""

from __future__ import annotations

import functools
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_ptp.common.validation import is_whole_number
from sb3_ptp.tdm import TDM
from sb3_ptp.tdm.policies import TAU_KEY

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")
ValueFunction = Callable[[np.ndarray, np.ndarray, np.ndarray, int | np.ndarray], np.ndarray]
StepsFunction = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
HER_REWARDS = ("auto", "sparse", "dense")


def sparse_reward_steps(q_values: np.ndarray, gamma: float) -> np.ndarray:
    """Steps to the goal from the value of a sparse ``-1 / 0`` reward with discount ``gamma``.

    A policy that first reaches the goal with its ``d``-th action (and stays) collects
    ``d - 1`` rewards of ``-1``: ``Q = -(1 - gamma^(d - 1)) / (1 - gamma)``, so
    ``d = 1 + log(1 + (1 - gamma) Q) / log(gamma)``. Values at or above 0 give 1 step;
    values at or below ``-1 / (1 - gamma)`` (never reached) give ``inf``.

    :raises ValueError: for a discount outside ``(0, 1)``, where the steps are undefined
    """
    if not 0.0 < gamma < 1.0:
        raise ValueError(
            f"step counts from a discounted value need 0 < gamma < 1, got gamma={gamma}"
        )
    ratio = 1.0 + (1.0 - gamma) * np.minimum(np.asarray(q_values, dtype=float), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        steps = 1.0 + np.log(ratio) / np.log(gamma)
    return np.where(ratio > 0.0, steps, np.inf)


def tdm_steps(
    horizons: np.ndarray,
    values: np.ndarray,
    start_values: np.ndarray,
    tolerance: float,
    reach: float,
) -> np.ndarray:
    """Steps a TDM needs, from its values ``V(s, g, h)`` on a grid of horizons.

    Within the largest horizon ``H``, ``adaptive_horizon``'s rule, interpolated: the first
    ``h`` at which the value, linear between the grid points and starting at
    ``start_values`` (minus the distance now) at ``h = 0``, reaches ``V(s, g, H) -
    tolerance``. That holds where the goal is reached, ``V(s, g, H) >= -reach``.
    Otherwise the goal lies beyond ``H``, where the value vouches for nothing: every
    ``reach`` of value still missing at ``H`` is counted as another ``H`` steps,
    ``H * (1 + (-V(s, g, H) - reach) / reach)``. That ranks such goals (nearer ones
    first) and makes the planner prefer chains of segments the value can judge.

    :param horizons: ``(G,)`` increasing grid horizons, the last one ``H``
    :param values: ``(n, G)`` values at those horizons
    :param start_values: ``(n,)`` values at horizon 0
    :param tolerance: value a shorter horizon may lose
    :param reach: value left at ``H`` (minus the distance expected) that still counts as
        reaching the goal
    :return: ``(n,)`` steps, at least 1
    """
    h = np.concatenate([[0.0], np.asarray(horizons, dtype=float)])
    v = np.concatenate([np.asarray(start_values, float)[:, None], values], axis=1)
    level = v[:, -1] - tolerance
    first = np.argmax(v >= level[:, None], axis=1)
    rows = np.arange(len(v))
    lower = np.maximum(first - 1, 0)
    v_lo, v_hi = v[rows, lower], v[rows, first]
    fraction = np.clip((level - v_lo) / np.maximum(v_hi - v_lo, 1e-12), 0.0, 1.0)
    within = h[lower] + fraction * (h[first] - h[lower])
    beyond = h[-1] * (1.0 + (-v[:, -1] - reach) / reach)
    return np.maximum(np.where(v[:, -1] >= -reach, within, beyond), 1.0)


def check_goal_conditioned(observation_space: spaces.Space) -> spaces.Dict:
    """Return ``observation_space`` if it is a goal-conditioned Dict space, else raise."""
    if not isinstance(observation_space, spaces.Dict) or not set(GOAL_KEYS) <= set(
        observation_space.spaces
    ):
        raise TypeError(
            "PlanningWrapper needs a goal-conditioned model: its observation space must be a "
            f"Dict with keys {GOAL_KEYS}, got {observation_space}"
        )
    for key in GOAL_KEYS:
        if not isinstance(observation_space[key], spaces.Box):
            raise TypeError(
                f"observation_space[{key!r}] must be a Box, got {observation_space[key]}"
            )
    if observation_space["achieved_goal"].shape != observation_space["desired_goal"].shape:
        raise TypeError("achieved_goal and desired_goal must have the same shape")
    return observation_space


class ValueAdapter(ABC):
    """Value ``V(s, g, T)`` of a goal-conditioned model and its policy's observation.

    :param observation_space: the model's goal-conditioned Dict observation space
    """

    #: the longest segment (in steps) the value can judge; None: any
    max_horizon: int | None = None
    #: whether the value depends on the horizon (needed by ``adaptive_horizon``)
    has_horizon: bool = True
    #: why ``steps`` is unavailable (None: it is available)
    steps_unavailable: str | None = None
    #: the distance within which the model's reward counts a goal reached, where it has
    #: one (a sparse reward's threshold, probed from the env); None: unknown
    success_radius: float | None = None
    #: the value a shorter horizon may lose and still do as well (None: unknown)
    tolerance: float | None = None
    #: steps the policy takes past its step count to arrive at a point (0: the counts are
    #: arrival times; None: unknown, the agent's moves were not seen; :func:`arrival_steps`)
    arrival_steps: float | None = 0.0

    def __init__(self, observation_space: spaces.Space) -> None:
        self.observation_space = check_goal_conditioned(observation_space)

    def calibrate(self, seen_states: dict[str, np.ndarray] | None) -> None:
        """Scale what this value's step counts need to the states the agent has seen (None:
        none seen); a no-op for values whose steps need no scale."""
        return None

    def steps(
        self, observation: np.ndarray, achieved_goal: np.ndarray, desired_goal: np.ndarray
    ) -> np.ndarray:
        """Steps the policy needs from each of ``n`` states to its goal, shape ``(n,)``
        (floats, at least 1; ``inf`` where the value says it never gets there).

        :raises NotImplementedError: where this value cannot tell (``steps_unavailable``)
        """
        raise NotImplementedError(self.steps_unavailable or f"{type(self).__name__} has no steps")

    @abstractmethod
    def values(
        self,
        observation: np.ndarray,
        achieved_goal: np.ndarray,
        desired_goal: np.ndarray,
        horizon: int | np.ndarray,
    ) -> np.ndarray:
        """Values of ``n`` (state, goal) pairs with ``horizon`` steps to go (one for all, or
        one per pair), shape ``(n,)``."""

    def policy_observation(
        self, observation: dict[str, np.ndarray], goals: np.ndarray, steps_left: np.ndarray
    ) -> dict[str, np.ndarray]:
        """The batched observation that makes the policy pursue ``goals`` ``(n, goal_dim)``
        with ``steps_left`` ``(n,)`` steps to go (default: replace ``desired_goal``)."""
        policy_obs = dict(observation)
        policy_obs["desired_goal"] = goals.astype(observation["desired_goal"].dtype)
        return policy_obs


class FunctionValue(ValueAdapter):
    """A plain function as the value: ``fn(observation, achieved_goal, desired_goal,
    horizon) -> (n,)`` on numpy batches (an oracle, or a hand-written model); ``horizon``
    is an int, or an ``(n,)`` array of per-pair horizons (``adaptive_horizon``).

    :param steps_fn: ``steps_fn(observation, achieved_goal, desired_goal) -> (n,)``, the
        steps the policy needs (needed by the step-count planner)
    """

    def __init__(
        self,
        fn: ValueFunction,
        observation_space: spaces.Space,
        steps_fn: StepsFunction | None = None,
    ) -> None:
        super().__init__(observation_space)
        self.fn = fn
        self.steps_fn = steps_fn
        if steps_fn is None:
            self.steps_unavailable = "this FunctionValue was given no steps_fn"

    def steps(
        self, observation: np.ndarray, achieved_goal: np.ndarray, desired_goal: np.ndarray
    ) -> np.ndarray:
        if self.steps_fn is None:
            return super().steps(observation, achieved_goal, desired_goal)
        return np.asarray(self.steps_fn(observation, achieved_goal, desired_goal), float)

    def values(
        self,
        observation: np.ndarray,
        achieved_goal: np.ndarray,
        desired_goal: np.ndarray,
        horizon: int | np.ndarray,
    ) -> np.ndarray:
        return np.asarray(self.fn(observation, achieved_goal, desired_goal, horizon), float)


class _TorchValue(ValueAdapter):
    """Shared numpy <-> torch plumbing for adapters around SB3 networks."""

    def __init__(self, model: BaseAlgorithm) -> None:
        super().__init__(model.observation_space)
        self.model = model
        self.device = model.device

    def _tensor(self, array: np.ndarray) -> th.Tensor:
        return th.as_tensor(np.array(array, dtype=np.float32), device=self.device)

    def _obs(
        self, observation: np.ndarray, achieved_goal: np.ndarray, desired_goal: np.ndarray
    ) -> dict[str, th.Tensor]:
        return {
            "observation": self._tensor(observation),
            "achieved_goal": self._tensor(achieved_goal),
            "desired_goal": self._tensor(desired_goal),
        }


class HerValue(_TorchValue):
    """``V(s, g) = min_k Q_k(s, pi(s, g), g)`` for TD3, DDPG and SAC trained with HER (the
    smallest of the critics, as their own targets use it).

    Their critics have no horizon input, so ``horizon`` is ignored. With a sparse
    reward of two levels (``-1 / 0`` as SB3's tasks, ``0 / 1`` as PointMaze's) the value
    counts steps (:meth:`as_minus_one_zero`, then :func:`sparse_reward_steps` with the
    model's ``gamma``; for SAC the entropy bonus makes that approximate). A dense
    reward sums distances along the way, which no step count can be read from without
    the policy's speed, so ``steps`` refuses it. A reward scale
    (:class:`~sb3_ptp.common.baselines.ScaledHerReplayBuffer`) is divided out of the step
    counts.

    :param model: the trained model
    :param reward: ``"sparse"``, ``"dense"``, or ``"auto"``: ask the model's env's
        ``compute_reward`` (sparse when it gives one value at the goal and one lower value
        far from it); a ``"sparse"`` reward's levels come from the env where it is
        sparse, else are -1 / 0
    """

    has_horizon = False

    def __init__(self, model: TD3 | SAC, reward: str = "auto") -> None:
        super().__init__(model)
        extra = set(self.observation_space.spaces) - set(GOAL_KEYS)
        if extra:
            raise TypeError(f"cannot build Q(s, pi(s, g), g) with observation keys {sorted(extra)}")
        if reward not in HER_REWARDS:
            raise ValueError(f"reward must be one of {HER_REWARDS}, got {reward!r}")
        self._is_sac = isinstance(model, SAC)
        self.gamma = float(model.gamma)
        self._scale = float(model.replay_buffer_kwargs.get("reward_scale", 1.0))
        detected, levels = _detect_reward(model) if reward != "dense" else ("dense", None)
        self.reward = detected if reward == "auto" else reward
        #: the sparse reward's ``(far, at the goal)`` levels (None for another reward)
        self.reward_levels = None
        if self.reward == "sparse":
            self.reward_levels = levels if detected == "sparse" else DEFAULT_SPARSE_LEVELS
            if detected != "sparse":
                warnings.warn(
                    f"HerValue: the env does not show its sparse reward's levels ({detected}), "
                    f"so they are taken as {DEFAULT_SPARSE_LEVELS} (far, at the goal); step "
                    "counts are wrong for other levels (e.g. 0 / 1): load the model with its "
                    "env",
                    stacklevel=2,
                )
        if self.reward != "sparse":
            self.steps_unavailable = (
                f"{type(model).__name__}'s reward is {self.reward}: step counts are read from "
                "the value of a sparse (two-level) reward only (train with "
                "reward_type='sparse', pass value=HerValue(model, reward='sparse') if it was, "
                "or value=FunctionValue(..., steps_fn=...))"
            )
        elif not 0.0 < self.gamma < 1.0:
            self.steps_unavailable = f"step counts need 0 < gamma < 1, got gamma={self.gamma}"

    @functools.cached_property
    def success_radius(self) -> float | None:  # probed on first use: only the lead needs it
        if self.reward_levels is None:
            return None
        return _success_radius(self.model, goal_level=self.reward_levels[1])

    def steps(
        self, observation: np.ndarray, achieved_goal: np.ndarray, desired_goal: np.ndarray
    ) -> np.ndarray:
        if self.steps_unavailable:
            return super().steps(observation, achieved_goal, desired_goal)
        q_values = self.values(observation, achieved_goal, desired_goal, 1) / self._scale
        return sparse_reward_steps(self.as_minus_one_zero(q_values), self.gamma)

    def as_minus_one_zero(self, q_values: np.ndarray) -> np.ndarray:
        """Values of the sparse reward's levels ``(far, goal)`` as those of a ``-1 / 0``
        reward: each reward ``r`` is ``(r - goal) / (goal - far)`` there, so each value
        ``Q`` is ``(Q - goal / (1 - gamma)) / (goal - far)`` (the task goes on after
        the goal is reached, as SB3's HER tasks and PointMaze do, collecting ``goal``)."""
        if self.reward_levels is None:
            raise ValueError(f"as_minus_one_zero needs a sparse reward, this one is {self.reward}")
        far, goal = self.reward_levels
        return (q_values - goal / (1.0 - self.gamma)) / (goal - far)

    def values(
        self,
        observation: np.ndarray,
        achieved_goal: np.ndarray,
        desired_goal: np.ndarray,
        horizon: int | np.ndarray,
    ) -> np.ndarray:
        obs = self._obs(observation, achieved_goal, desired_goal)
        policy = self.model.policy
        with th.inference_mode():
            actions = policy.actor(obs, deterministic=True) if self._is_sac else policy.actor(obs)
            q_values = th.cat(policy.critic(obs, actions), dim=1).amin(dim=1)
        return q_values.cpu().numpy().astype(float)


#: goal pairs the reward detection asks the env about
PROBE_PAIRS = 64


def _probe_goals(model: BaseAlgorithm) -> np.ndarray:
    """Goals to ask the env's reward about: up to :data:`PROBE_PAIRS` achieved goals of
    the replay buffer, evenly spread over it, where it holds any (a latent goal env
    rewards only latents its own images produced), else points along the goal space's
    diagonal (finite bounds, else -1 and 1), spaced so that consecutive ones lie at
    different distances (a dense reward then gives different values)."""
    buffer = getattr(model, "replay_buffer", None)
    stored = getattr(buffer, "observations", None)
    count = 0 if buffer is None else (buffer.buffer_size if buffer.full else buffer.pos)
    space = model.observation_space["desired_goal"]
    if isinstance(stored, dict) and count > 0:
        goals = stored["achieved_goal"][:count].reshape(-1, *space.shape)
        rows = np.unique(np.linspace(0, len(goals) - 1, PROBE_PAIRS).astype(int))
        return goals[rows].astype(space.dtype)
    low = np.where(np.isfinite(space.low), space.low, -1.0)
    high = np.where(np.isfinite(space.high), space.high, 1.0)
    along = np.array([0.0, 0.25, 0.5, 1.0])[:, None]
    return (low + along * (high - low)).astype(space.dtype)


#: the levels of the sparse reward ``HerValue`` assumes where the env cannot be asked:
#: ``(far from the goal, at the goal)``, SB3's and Gymnasium-Robotics' fetch tasks'
DEFAULT_SPARSE_LEVELS = (-1.0, 0.0)


def _detect_reward(model: BaseAlgorithm) -> tuple[str, tuple[float, float] | None]:
    """The kind of the model's env's reward and, for a sparse one, its two levels ``(far,
    at the goal)``: ``"sparse"`` if ``compute_reward`` gives every probe goal one value for
    itself and every pair of them that value or one lower value, the lower one at least
    once (-1 / 0 as SB3's and the fetch tasks', 0 / 1 as PointMaze's); ``"dense"`` for any
    other reward; ``"unknown"`` without an env, or where the env cannot reward the probe
    goals (a latent env with a true-state reward and an empty replay buffer)."""
    env = model.get_env()
    if env is None:
        return "unknown", None
    goals = _probe_goals(model)
    others = np.roll(goals, 1, axis=0)
    infos = [{} for _ in goals]
    try:
        rewards = np.asarray(env.env_method("compute_reward", goals, others, infos, indices=[0])[0])
        at_goal = np.asarray(
            env.env_method("compute_reward", goals, goals.copy(), infos, indices=[0])[0]
        )
    except KeyError:
        return "unknown", None
    goal_level = float(at_goal.flat[0])
    if not np.allclose(at_goal, goal_level):
        return "dense", None
    lower = rewards[~np.isclose(rewards, goal_level)]
    if len(lower) == 0 or not np.allclose(lower, lower.flat[0]) or lower.flat[0] > goal_level:
        return "dense", None
    return "sparse", (float(lower.flat[0]), goal_level)


#: halvings of the bracket in the success-radius probe (2**-40 of its first width)
RADIUS_BISECTIONS = 40


def _success_radius(model: BaseAlgorithm, goal_level: float = 0.0) -> float | None:
    """The median distance, from each probe goal in a fixed random direction, at which the
    env's sparse reward turns from ``goal_level`` (reached) to the lower one, by bisection;
    None without an env, or where the reward does not turn within the goal space's extent
    (or a million units)."""
    env = model.get_env()
    if env is None:
        return None
    goals = _probe_goals(model).astype(float)
    directions = np.random.default_rng(0).normal(size=goals.shape)
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    infos = [{} for _ in goals]
    space = model.observation_space["desired_goal"]
    span = space.high - space.low
    far = float(np.linalg.norm(span)) if np.isfinite(span).all() else 1e6

    def reached(distances: np.ndarray) -> np.ndarray:
        others = (goals + distances[:, None] * directions).astype(space.dtype)
        rewards = env.env_method(
            "compute_reward", goals.astype(space.dtype), others, infos, indices=[0]
        )[0]
        return np.isclose(np.asarray(rewards, dtype=float), goal_level)

    try:
        turns = ~reached(np.full(len(goals), far))
        low, high = np.zeros(len(goals)), np.full(len(goals), far)
        for _ in range(RADIUS_BISECTIONS):
            middle = (low + high) / 2
            inside = reached(middle)
            low, high = np.where(inside, middle, low), np.where(inside, high, middle)
    except KeyError:
        return None
    return float(np.median(high[turns])) if turns.any() else None


class TDMValue(_TorchValue):
    """``V(s, g, T) = TDM.value(s, g, tau = T - 1)`` (paper Eq. 1), and the steps left
    given to the policy as its ``"tau"`` entry.

    TDM's ``tau`` counts the steps left after the current one (the reward comes when
    ``tau == 0``), so ``T`` steps to go is ``tau = T - 1``.

    :param model: the trained TDM
    :param reduction: how vectorized values become scalars: ``"sum"`` (minus the L1
        distance the policy expects to remain) or ``"norm"`` (minus its Euclidean norm)
    :param tolerance: the value a shorter horizon may lose in ``steps``, in the value's
        units (default: :func:`spread_tolerances` on the seen states, see :meth:`calibrate`)
    :param reach: the value left at the largest horizon that still counts as reaching
        the goal in ``steps`` (minus the summed distance expected to remain, times
        ``reward_scale``; :func:`tdm_steps`; default: calibrated as ``tolerance``)
    :param n_horizons: horizons evaluated per pair in ``steps`` (evenly spaced up to
        ``max_tau + 1``; the value in between is interpolated): more is finer and costs
        one value row per pair each
    """

    def __init__(
        self,
        model: TDM,
        reduction: str = "sum",
        tolerance: float | None = None,
        reach: float | None = None,
        n_horizons: int = 3,
    ) -> None:
        super().__init__(model)
        if reduction not in ("sum", "norm"):
            raise ValueError(f"reduction must be 'sum' or 'norm', got {reduction!r}")
        if tolerance is not None and not tolerance >= 0:
            raise ValueError(f"tolerance must be >= 0, got {tolerance}")
        if reach is not None and not reach > 0:
            raise ValueError(f"reach must be > 0, got {reach}")
        if not (is_whole_number(n_horizons) and n_horizons >= 2):
            raise ValueError(f"n_horizons must be an integer >= 2, got {n_horizons}")
        self.reduction = reduction
        self.tolerance = None if tolerance is None else float(tolerance)
        self.reach = None if reach is None else float(reach)
        self.max_horizon = model.max_tau + 1
        grid = np.linspace(0, self.max_horizon, int(n_horizons) + 1)[1:]
        self.horizons = np.unique(np.maximum(np.round(grid), 1)).astype(np.int64)
        self._scale = float(model.replay_buffer_kwargs.get("reward_scale", 1.0))
        if not model.vectorized:
            self.steps_unavailable = (
                "TDM.steps needs a vectorized critic (its value at horizon 0 is the distance); "
                "give value_fn with a steps_fn"
            )

    def steps(
        self, observation: np.ndarray, achieved_goal: np.ndarray, desired_goal: np.ndarray
    ) -> np.ndarray:
        if self.steps_unavailable:
            return super().steps(observation, achieved_goal, desired_goal)
        if self.tolerance is None or self.reach is None:
            raise RuntimeError(
                "TDMValue's tolerances are not set: call calibrate(seen_states) (PlanningWrapper "
                "does) or give tolerance= and reach="
            )
        n, g = len(observation), len(self.horizons)
        values = self.values(
            np.repeat(observation, g, axis=0),
            np.repeat(achieved_goal, g, axis=0),
            np.repeat(desired_goal, g, axis=0),
            np.tile(self.horizons, n),
        ).reshape(n, g)
        offset = np.asarray(achieved_goal, float) - np.asarray(desired_goal, float)
        distance = (
            np.abs(offset).sum(-1) if self.reduction == "sum" else np.linalg.norm(offset, axis=-1)
        )
        return tdm_steps(self.horizons, values, -self._scale * distance, self.tolerance, self.reach)

    def calibrate(self, seen_states: dict[str, np.ndarray] | None) -> None:
        """Set the tolerances not given to fractions of the distances between the states
        the agent has seen (:func:`spread_tolerances`), so that they are in the units of
        this model's value, whatever the env's coordinates. Without seen states they fall
        back to :data:`UNCALIBRATED_TOLERANCES`, with a warning."""
        if self.tolerance is None or self.reach is None:
            self._calibrate_tolerances(seen_states)
        self.arrival_steps = arrival_steps(self, seen_states)

    def _calibrate_tolerances(self, seen_states: dict[str, np.ndarray] | None) -> None:
        if seen_states is None or len(seen_states.get("achieved_goal", ())) < 2:
            warnings.warn(
                "TDMValue: no seen states to scale the step counts' tolerances on (the model "
                f"has no filled replay buffer), so they are {UNCALIBRATED_TOLERANCES}, in the "
                "pointmass's units: call model.load_replay_buffer, give "
                "SubgoalSpace(seen_states=...), or TDMValue(model, tolerance=..., reach=...)",
                stacklevel=3,
            )
            tolerance, reach = UNCALIBRATED_TOLERANCES
        else:
            tolerance, reach = spread_tolerances(self, seen_states)
        self.tolerance = tolerance if self.tolerance is None else self.tolerance
        self.reach = reach if self.reach is None else self.reach

    def values(
        self,
        observation: np.ndarray,
        achieved_goal: np.ndarray,
        desired_goal: np.ndarray,
        horizon: int | np.ndarray,
    ) -> np.ndarray:
        with th.inference_mode():
            values = self.model.value(
                self._tensor(observation),
                self._tensor(desired_goal),
                self._tensor(np.asarray(horizon) - 1),
                self.reduction,
            )
        return values.cpu().numpy().astype(float)

    def policy_observation(
        self, observation: dict[str, np.ndarray], goals: np.ndarray, steps_left: np.ndarray
    ) -> dict[str, np.ndarray]:
        policy_obs = super().policy_observation(observation, goals, steps_left)
        policy_obs[TAU_KEY] = (steps_left - 1).astype(np.float32)[:, None]
        return policy_obs


#: :func:`calibrated_tolerances`: multiples of a TDM's error floor (chosen on the tuning
#: set, where the state TDM's floor of about 0.25 gives 0.2 and 1.0)
TOLERANCE_PER_FLOOR = 0.8
REACH_PER_FLOOR = 4.0
#: ``(tolerance, reach)`` where there are no seen states to calibrate on (with a warning)
UNCALIBRATED_TOLERANCES = (0.2, 1.0)
#: :func:`spread_tolerances`, the default: fractions of the mean distance between two seen
#: states (chosen on the tuning set: the pointmass's 4.8 gives its 0.2 and 1.0, and the
#: U-maze's 2.0 gives 0.08 and 0.41, where its graph search needs at least about 0.05 and
#: 0.25 and the move-based ones, 0.023 and 0.115, leave it at 0%)
TOLERANCE_PER_SPREAD = 0.04
REACH_PER_SPREAD = 0.2
#: seen-state pairs :func:`spread_tolerances` measures
SPREAD_PAIRS = 4000
#: :func:`move_tolerances`: multiples of the agent's top speed, the 90th percentile of the
#: length of its moves (chosen on the tuning set: the pointmass's 0.31 gives about the
#: 0.2 and 1.0 its planners were tuned with)
MOVE_QUANTILE = 90.0
TOLERANCE_PER_MOVE = 0.65
REACH_PER_MOVE = 3.2


def _distances(value: TDMValue, offsets: np.ndarray) -> np.ndarray:
    """Lengths of ``offsets`` as the value measures distance, in its units."""
    if value.reduction == "sum":
        lengths = np.abs(offsets).sum(axis=-1)
    else:
        lengths = np.linalg.norm(offsets, axis=-1)
    return value._scale * lengths[np.isfinite(lengths)]


def spread_tolerances(
    value: TDMValue, seen_states: dict[str, np.ndarray], seed: int = 0
) -> tuple[float, float]:
    """``(tolerance, reach)`` of :func:`tdm_steps` as fractions of the seen states' spread.

    The spread is the mean distance between two seen achieved goals drawn at random
    (:data:`SPREAD_PAIRS` pairs, measured as the value measures distance, summed per
    dimension for ``"sum"``, Euclidean for ``"norm"``, in its units); the tolerances are
    :data:`TOLERANCE_PER_SPREAD` and :data:`REACH_PER_SPREAD` times it. Scaling an env's
    coordinates scales both, so the step counts do not change; the task's size, not the
    agent's speed or the TDM's precision at its own state, sets them (both of those were
    measured too small on the tuning set's PointMaze: docs/planning.md).

    :param seen_states: dict with an ``"achieved_goal"`` array of at least two states
    :raises ValueError: if the seen states do not spread
    """
    goals = np.asarray(seen_states["achieved_goal"], float)
    pairs = np.random.default_rng(seed).integers(len(goals), size=(2, SPREAD_PAIRS))
    spread = float(np.mean(_distances(value, goals[pairs[0]] - goals[pairs[1]])))
    if not spread > 0:
        raise ValueError("spread_tolerances needs seen states at more than one place")
    return TOLERANCE_PER_SPREAD * spread, REACH_PER_SPREAD * spread


def top_speed(value: TDMValue, seen_states: dict[str, np.ndarray]) -> float | None:
    """The agent's top speed: the :data:`MOVE_QUANTILE` percentile of the length of the
    moves ``achieved_goal -> next_achieved_goal`` in ``seen_states`` (those that moved),
    measured as the value measures distance (summed per dimension for ``"sum"``, the
    Euclidean norm for ``"norm"``) and in its units (times ``reward_scale``); None where
    no seen state moved or the states have no ``next_achieved_goal``."""
    if "next_achieved_goal" not in seen_states:
        return None
    moves = np.asarray(seen_states["next_achieved_goal"], float) - np.asarray(
        seen_states["achieved_goal"], float
    )
    lengths = _distances(value, moves)
    lengths = lengths[lengths > 0]
    return float(np.percentile(lengths, MOVE_QUANTILE)) if len(lengths) else None


def arrival_steps(value: TDMValue, seen_states: dict[str, np.ndarray] | None) -> float | None:
    """Steps a TDM's count leaves out of arriving at a point: :func:`tdm_steps` stops
    where the value comes within ``tolerance`` of its last, a stretch the agent covers
    in ``tolerance / top_speed`` steps (:func:`top_speed`). A chain of sub-goals pays it
    once per sub-goal, which the policy must reach before it is passed; scaling an env's
    coordinates scales both, so it does not change. None where no move was seen (no
    ``next_achieved_goal``, or none moved)."""
    speed = (
        None if seen_states is None or value.tolerance is None else top_speed(value, seen_states)
    )
    return value.tolerance / speed if speed else None


def move_tolerances(value: TDMValue, seen_states: dict[str, np.ndarray]) -> tuple[float, float]:
    """``(tolerance, reach)`` of :func:`tdm_steps` in the agent's own moves (an alternative
    to :func:`spread_tolerances`, too small where the agent moves little per step).

    The tolerances are :data:`TOLERANCE_PER_MOVE` and :data:`REACH_PER_MOVE` times the
    agent's top speed (:func:`top_speed`). Scaling an env's coordinates scales both, so
    the step counts do not change.

    :param seen_states: dict with ``"achieved_goal"`` and ``"next_achieved_goal"`` arrays
    :raises ValueError: if no seen state moved
    """
    speed = top_speed(value, seen_states)
    if speed is None:
        raise ValueError("move_tolerances needs seen states that moved (next_achieved_goal)")
    return TOLERANCE_PER_MOVE * speed, REACH_PER_MOVE * speed


def calibrated_tolerances(
    model: TDM, seen_states: dict[str, np.ndarray], max_states: int = 2000
) -> tuple[float, float]:
    """``(horizon_tolerance, reach_tolerance)`` for ``model`` on its own scale.

    A TDM at its goal should value it 0 at every horizon; the median of what it leaves
    instead, ``-V(s, s, H)`` over seen states, is its error floor, and both tolerances of
    :func:`tdm_steps` are multiples of it (:data:`TOLERANCE_PER_FLOOR`,
    :data:`REACH_PER_FLOOR`). On the pointmass the state TDM's floor is about 0.25, which
    gives the defaults 0.2 and 1.0; a TDM on VAE latents leaves about twice as much, and
    with the defaults counts most reachable goals as out of reach.

    :param seen_states: dict with ``"observation"`` and ``"achieved_goal"`` arrays
    :param max_states: at most this many of them are used (the first ones)
    """
    observations = np.asarray(seen_states["observation"])[:max_states]
    goals = np.asarray(seen_states["achieved_goal"])[:max_states]
    if len(goals) == 0:
        raise ValueError("calibrated_tolerances needs at least one seen state")
    value = TDMValue(model, tolerance=0.0, reach=1.0)  # the values alone: no step counts
    floor = float(np.median(-value.values(observations, goals, goals, value.max_horizon)))
    floor = max(floor, 1e-6)
    return TOLERANCE_PER_FLOOR * floor, REACH_PER_FLOOR * floor


def make_value_adapter(model: Any, **kwargs: Any) -> ValueAdapter:
    """The value adapter for ``model``: TDM, or TD3 / DDPG / SAC trained with HER.

    :param kwargs: passed to the adapter (``TDMValue`` or ``HerValue``)
    :raises TypeError: for any other model, or one without a goal-conditioned Dict
        observation space
    """
    if isinstance(model, TDM):
        return TDMValue(model, **kwargs)
    if isinstance(model, (TD3, SAC)):  # DDPG is a TD3 subclass
        check_goal_conditioned(model.observation_space)
        return HerValue(model, **kwargs)
    raise TypeError(
        "PlanningWrapper needs V(s, g, T) from the model: pass an sb3_ptp.TDM, or a TD3, "
        "DDPG or SAC trained on a goal-conditioned Dict observation space (HER), or give "
        f"value_fn= explicitly; got {type(model).__name__}"
    )
