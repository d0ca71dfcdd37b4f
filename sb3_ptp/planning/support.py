"""Keep sub-goals near states the agent has seen.

A learned value is only trustworthy where its training data lie: a sub-goal inside a wall
was never visited, and its value is whatever the network extrapolates, often that it is
close to everything. CEM then finds exactly those sub-goals. ``SeenStates`` accepts a
candidate only within ``radius`` of a seen state, so a planner without an ``is_valid``
of the task's own still plans through places the policy has been.
"""

from __future__ import annotations

import numpy as np

#: seen states kept for the check (drawn uniformly); more is finer and slower
SUPPORT_STATES = 5000
#: default radius: this many times the median distance of a kept state to its nearest
#: neighbour among them
RADIUS_FACTOR = 2.0


class SeenStates:
    """Whether points lie within ``radius`` of a set of seen goals (batched, brute force).

    :param goals: ``(m, goal_dim)`` achieved goals of seen states
    :param radius: the largest distance to a seen state; default :data:`RADIUS_FACTOR`
        times the median nearest-neighbour distance among the kept states
    :param max_states: at most this many states are kept (drawn uniformly)
    :param seed: seed of that draw
    :raises ValueError: for fewer than 2 finite states, or a radius that is not positive
    """

    def __init__(
        self,
        goals: np.ndarray,
        radius: float | None = None,
        max_states: int = SUPPORT_STATES,
        seed: int | None = None,
    ) -> None:
        goals = np.asarray(goals, dtype=float)
        if goals.ndim != 2:
            raise ValueError(f"seen goals must have shape (m, goal_dim), got {goals.shape}")
        goals = goals[np.isfinite(goals).all(axis=1)]
        if len(goals) < 2:
            raise ValueError(f"need at least 2 finite seen states, got {len(goals)}")
        rng = np.random.default_rng(seed)
        if len(goals) > max_states:
            goals = goals[rng.choice(len(goals), size=max_states, replace=False)]
        self.goals = goals
        self._minus_twice_goals_t = (-2.0 * goals.T).astype(np.float32)
        self._goal_norms = (goals * goals).sum(axis=1).astype(np.float32)[None, :]
        if radius is None:
            radius = RADIUS_FACTOR * float(np.median(self._nearest(goals, exclude_self=True)))
        if not radius > 0:
            raise ValueError(f"radius must be > 0, got {radius}")
        self.radius = float(radius)

    def _nearest(self, points: np.ndarray, exclude_self: bool = False) -> np.ndarray:
        """Distance of each point ``(n, goal_dim)`` to its nearest seen goal (one matrix
        product: ``|p - g|^2 = |p|^2 - 2 p.g + |g|^2``, minimised over ``g``)."""
        points = np.asarray(points, dtype=np.float32)
        squared = points @ self._minus_twice_goals_t + self._goal_norms
        if exclude_self:
            np.fill_diagonal(squared, np.inf)
        nearest = squared.min(axis=1) + (points * points).sum(axis=1)
        return np.sqrt(np.maximum(nearest, 0.0))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Whether each point ``(..., goal_dim)`` is within ``radius`` of a seen goal."""
        points = np.asarray(points, dtype=float)
        flat = points.reshape(-1, self.goals.shape[1])
        near = self._nearest(flat) <= self.radius
        return (near & np.isfinite(flat).all(axis=1)).reshape(points.shape[:-1])
