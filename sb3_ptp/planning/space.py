"""The sub-goal space: where a planner's sub-goals may lie (bounds, validity, projection,
seen states, a learned density of them), and how a sub-goal becomes an observation for the
value and the policy."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_ptp.planning.density import SubgoalDensity, fit_points
from sb3_ptp.planning.support import SeenStates

PointFunction = Callable[[np.ndarray], np.ndarray]
#: ``SubgoalSpace(density=...)``'s name for a density fit on the seen states at bind
FIT_DENSITY = "fit"


def has_filled_buffer(model: Any) -> bool:
    """Whether the model has a Dict replay buffer with at least one transition."""
    buffer = getattr(model, "replay_buffer", None)
    if buffer is None or not isinstance(getattr(buffer, "observations", None), dict):
        return False
    return bool(buffer.full or buffer.pos > 0)


def replay_buffer_states(model: Any) -> dict[str, np.ndarray]:
    """The observations and achieved goals stored in ``model.replay_buffer``, and the
    achieved goals after each (``"next_achieved_goal"``: the agent's moves).

    :raises ValueError: if the model has no replay buffer or it is empty
    """
    buffer = getattr(model, "replay_buffer", None)
    if buffer is None or not isinstance(getattr(buffer, "observations", None), dict):
        raise ValueError(
            "the model has no replay buffer to take seen states from (after load, call "
            "model.load_replay_buffer), or give SubgoalSpace(seen_states=...)"
        )
    stored = buffer.buffer_size if buffer.full else buffer.pos
    if stored == 0:
        raise ValueError(
            "the model's replay buffer is empty: give SubgoalSpace(seen_states=...) or train first"
        )
    states = {
        key: buffer.observations[key][:stored].reshape(-1, *buffer.observations[key].shape[2:])
        for key in ("observation", "achieved_goal")
    }
    next_goals = getattr(buffer, "next_observations", {}).get("achieved_goal")
    if next_goals is not None:
        states["next_achieved_goal"] = next_goals[:stored].reshape(states["achieved_goal"].shape)
    return states


class SubgoalSpace:
    """Where sub-goals may lie.

    Every default is taken from the model when the wrapper binds the space
    (:meth:`bind`): bounds from the goal space, else from the seen states; seen states
    from the model's replay buffer.

    :param low: lower bounds of the sub-goals (default: the goal space's where finite,
        else the seen states' range; none with a ``project``, whose latent space is
        searched from a Gaussian)
    :param high: upper bounds of the sub-goals
    :param is_valid: ``points (..., goal_dim) -> bool (...)``: the task's own validity
        check (the paper's state penalty); planners never return an invalid sub-goal
    :param project: ``points (m, goal_dim) -> (m, goal_dim)``, applied to every candidate
        before it is scored (paper Section 4: decode, then encode). ``SeenStates.nearest``
        projects onto the seen states
    :param to_observation: the policy observation of a state whose achieved goal is a
        sub-goal, ``(m, goal_dim) -> (m, *obs_shape)``; default identity, which needs
        observation and goal of the same shape
    :param seen_states: dict with ``"observation"`` and ``"achieved_goal"`` arrays of
        states the agent has seen, and optionally ``"next_achieved_goal"``, where each
        move led (default: the model's replay buffer where filled)
    :param keep_near_seen: reject sub-goals farther from every seen state than the seen
        states are from each other (:class:`SeenStates`), since a learned value is only
        trustworthy where it was trained. Default: on, except with a ``project`` (the
        latent space's own check) and for planners that plan as the paper did
        (``Planner.keeps_near_seen``)
    :param density: a learned density of the seen states
        (:class:`~sb3_ptp.planning.density.SubgoalDensity`; the paper's Section 6 future
        work, in place of ``project``): CEM planners search its base space, each candidate
        the flow's image of a base point (:mod:`~sb3_ptp.planning.coordinates`), and
        sub-goals it does not contain (:meth:`SubgoalDensity.contains`) are invalid. A
        fitted density, an unfitted one to fit at bind on up to
        :data:`~sb3_ptp.planning.density.MAX_FIT_POINTS` distinct achieved goals of the
        seen states, or ``"fit"`` for ``SubgoalDensity()`` fit so. Graph search draws no
        candidates and ignores it
    :param density_fit_kwargs: keyword arguments of :meth:`SubgoalDensity.fit` for a
        density fit at bind (default: its defaults)
    """

    def __init__(
        self,
        low: float | np.ndarray | None = None,
        high: float | np.ndarray | None = None,
        is_valid: PointFunction | None = None,
        project: PointFunction | None = None,
        to_observation: PointFunction | None = None,
        seen_states: dict[str, np.ndarray] | None = None,
        keep_near_seen: bool | None = None,
        density: SubgoalDensity | str | None = None,
        density_fit_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if (low is None) != (high is None):
            raise ValueError("give both low and high of the sub-goal space, or neither")
        if isinstance(density, str) and density != FIT_DENSITY:
            raise ValueError(
                f"density must be a SubgoalDensity, {FIT_DENSITY!r} or None, got {density!r}"
            )
        if density is not None and not isinstance(density, (str, SubgoalDensity)):
            raise TypeError(f"density must be a SubgoalDensity, {FIT_DENSITY!r} or None")
        if density is not None and project is not None:
            raise ValueError(
                "give SubgoalSpace a density or a project, not both: CEM searches the "
                "density's base space, whose images need no projection"
            )
        self.low = low
        self.high = high
        self.is_valid = is_valid
        self.project = project
        self.to_observation = to_observation
        self.seen_states = seen_states
        self.keep_near_seen = keep_near_seen
        self.density: SubgoalDensity | None = (
            SubgoalDensity() if density == FIT_DENSITY else density  # type: ignore[assignment]
        )
        self.density_fit_kwargs = dict(density_fit_kwargs or {})
        self.support: SeenStates | None = None
        self.goal_dim = 0

    def bind(
        self, model: Any, observation_space: spaces.Dict, keep_near_seen: bool, seed: int
    ) -> None:
        """Fill in the defaults from ``model`` and its goal space.

        :param keep_near_seen: the planner's default for ``keep_near_seen``
        """
        goal_space = observation_space["desired_goal"]
        if len(goal_space.shape) != 1:
            raise TypeError(f"the goal space must be 1-D, got shape {goal_space.shape}")
        self.goal_dim = goal_space.shape[0]
        obs_shape = observation_space["observation"].shape
        if self.to_observation is None and obs_shape != goal_space.shape:
            raise ValueError(
                f"observation shape {obs_shape} differs from goal shape {goal_space.shape}: "
                "give SubgoalSpace(to_observation=...) to turn sub-goals into observations"
            )
        if self.seen_states is None and has_filled_buffer(model):
            self.seen_states = replay_buffer_states(model)
        if self.density is not None:
            self._bind_density(seed)
        if self.low is None:
            self.low, self.high = self._default_bounds(goal_space)
        if self.low is not None:
            self.low = np.broadcast_to(np.asarray(self.low, float), (self.goal_dim,))
            self.high = np.broadcast_to(np.asarray(self.high, float), (self.goal_dim,))
        if self.keep_near_seen is None:
            self.keep_near_seen = keep_near_seen and self.project is None
        if self.keep_near_seen and self.support is None:
            if self.seen_states is None:
                warnings.warn(
                    "keep_near_seen: the model has no filled replay buffer and no seen_states "
                    "were given, so sub-goals may lie where the value was never trained",
                    stacklevel=3,
                )
            else:
                seen = np.asarray(self.seen_states["achieved_goal"], dtype=float)
                if self.project is not None:
                    seen = self.project_points(seen)
                self.support = SeenStates(seen, seed=seed)

    def _bind_density(self, seed: int) -> None:
        """Fit the density on the seen states' achieved goals unless it is fitted, and
        check that it models points of the goals' size."""
        density = self.density
        if not density.fitted:
            if self.seen_states is None:
                raise ValueError(
                    "SubgoalSpace(density=...) fits its density on seen states: the model has "
                    "no filled replay buffer, so give SubgoalSpace(seen_states=...) or a "
                    "fitted SubgoalDensity"
                )
            rng = np.random.default_rng(seed)
            goals = fit_points(self.seen_states["achieved_goal"], rng)
            if density.dim is not None and density.dim != self.goal_dim:
                raise ValueError(
                    f"the density models points of {density.dim} dimensions, the goals have "
                    f"{self.goal_dim}: make it SubgoalDensity(dim={self.goal_dim}) or leave "
                    "dim out"
                )
            settings = {"seed": int(rng.integers(2**31)), **self.density_fit_kwargs}
            density.fit(goals, **settings)
        if density.dim != self.goal_dim:
            raise ValueError(
                f"the density models points of {density.dim} dimensions, the goals have "
                f"{self.goal_dim}: fit it on the goals the policy sees (VAE latents for an "
                "image env)"
            )

    @property
    def bounded(self) -> bool:
        return self.low is not None

    def _checks(self) -> list[PointFunction]:
        """The checks of :meth:`validity`: the task's, the seen-state support's and the
        density's (:meth:`SubgoalDensity.contains`)."""
        has_floor = self.density is not None and self.density.config.log_prob_floor is not None
        density = self.density.contains if has_floor else None
        return [check for check in (self.is_valid, self.support, density) if check is not None]

    @property
    def checks(self) -> bool:
        """Whether :meth:`validity` checks anything."""
        return bool(self._checks())

    def _default_bounds(self, goal_space: spaces.Box) -> tuple[np.ndarray | None, ...]:
        """The goal space's bounds where finite, else the range of the seen goals (none for
        a projected latent space, or without seen states)."""
        if goal_space.is_bounded():
            return goal_space.low, goal_space.high
        if self.project is not None or self.seen_states is None:
            return None, None
        seen = np.asarray(self.seen_states["achieved_goal"], dtype=float)
        seen = seen[np.isfinite(seen).all(axis=1)]
        if len(seen) == 0:
            return None, None
        low = np.where(np.isfinite(goal_space.low), goal_space.low, seen.min(axis=0))
        high = np.where(np.isfinite(goal_space.high), goal_space.high, seen.max(axis=0))
        return low, high

    def project_points(self, points: np.ndarray) -> np.ndarray:
        """``project`` on ``(m, goal_dim)`` points (identity without one), shape checked."""
        if self.project is None:
            return points
        out = np.asarray(self.project(points))
        if out.shape != points.shape:
            raise ValueError(
                f"project must map sub-goals of shape {points.shape} to the same shape, "
                f"got {out.shape}"
            )
        return out

    def as_observation(self, subgoals: np.ndarray) -> np.ndarray:
        """The observations of states at ``subgoals`` ``(m, goal_dim)``."""
        if self.to_observation is None:
            return subgoals
        return np.asarray(self.to_observation(subgoals))

    def validity(self, points: np.ndarray) -> np.ndarray | None:
        """``is_valid``, the seen-state check and the density's of ``points``
        ``(..., goal_dim)``, shape ``(...)``; None where the space checks nothing."""
        checks = self._checks()
        if not checks:
            return None
        valid = np.ones(points.shape[:-1], dtype=bool)
        for check in checks:
            valid &= np.asarray(check(points), dtype=bool).reshape(valid.shape)
        return valid
