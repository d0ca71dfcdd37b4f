"""Keep sub-goals near states the agent has seen.

A learned value is only trustworthy where its training data lie: a sub-goal inside a wall
was never visited, and its value is whatever the network extrapolates, often that it is
close to everything. CEM then finds exactly those sub-goals. ``SeenStates`` accepts a
candidate only within ``radius`` of a seen state, so a planner without an ``is_valid``
of the task's own still plans through places the policy has been.

In a few dimensions the check, and the search for a point's nearest seen state, look
only at the seen states of the neighbouring grid cells (:class:`CellIndex`, cells as wide
as the radius); elsewhere, where the cells would hold too many states to gain, and for
points with no seen state within the radius, every point is compared with every seen
state. Both give the same answer (tests check it).
"""

from __future__ import annotations

import numpy as np

#: seen states kept for the check (drawn uniformly); more is finer and slower
SUPPORT_STATES = 5000
#: default radius: this many times the median distance of a kept state to its nearest
#: neighbour among them
RADIUS_FACTOR = 2.0
#: goal spaces of at most this many dimensions get a :class:`CellIndex` (3^dim cells
#: are looked at per point)
CELL_INDEX_MAX_DIM = 4
#: each coarser :class:`CellIndex` for the nearest-state search has cells this many times
#: wider than the one before
COARSER_CELLS = 4.0
#: points compared with all seen states at once in the plain path
NEAREST_CHUNK = 1024


class CellIndex:
    """Exact fixed-radius neighbour test on a grid of cells as wide as the radius: a seen
    state within ``radius`` of a point lies in the point's cell or a neighbouring one.

    :param goals: ``(m, dim)`` finite seen goals
    :param radius: the distance that counts as near
    """

    def __init__(self, goals: np.ndarray, radius: float) -> None:
        self.radius = radius
        cells = np.floor(goals / radius).astype(np.int64)
        # cells are numbered in a box one cell wider than the seen states on every side
        self._low = cells.min(axis=0) - 1
        self._shape = cells.max(axis=0) - self._low + 2
        keys = self._keys(cells)
        order = np.argsort(keys, kind="stable")
        self._order = order  # sorted row -> row of the goals given
        self._goals = goals[order]
        self._cell_keys, self._cell_starts, self._cell_counts = np.unique(
            keys[order], return_index=True, return_counts=True
        )
        dim = goals.shape[1]
        self._offsets = np.stack(np.meshgrid(*[[-1, 0, 1]] * dim, indexing="ij"), -1).reshape(
            -1, dim
        )

    @property
    def mean_candidates(self) -> float:
        """Seen states compared per point on average over the seen states themselves."""
        return float((self._cell_counts**2).sum() / len(self._goals) * len(self._offsets))

    def _keys(self, cells: np.ndarray) -> np.ndarray:
        """One integer per cell (row-major in the numbered box)."""
        return np.ravel_multi_index(tuple((cells - self._low).T), tuple(self._shape))

    def _pairs(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every (point, seen state of its own or a neighbouring cell) pair of the finite
        ``points`` ``(n, dim)``: the point's row, the state's row in sorted order and their
        squared distance."""
        # far-away points are clipped onto the numbered box's rim, whose cells are empty
        cells = np.clip(np.floor(points / self.radius), self._low, self._low + self._shape - 1)
        cells = cells.astype(np.int64)
        neighbours = (cells[:, None, :] + self._offsets[None]).reshape(-1, points.shape[1])
        inside = ((neighbours >= self._low) & (neighbours < self._low + self._shape)).all(1)
        keys = np.zeros(len(neighbours), dtype=np.int64)
        keys[inside] = self._keys(neighbours[inside])
        slot = np.minimum(np.searchsorted(self._cell_keys, keys), len(self._cell_keys) - 1)
        found = inside & (self._cell_keys[slot] == keys)
        counts = np.where(found, self._cell_counts[slot], 0)
        total = int(counts.sum())
        pair_point = np.repeat(np.arange(len(neighbours)) // len(self._offsets), counts)
        first = np.repeat(self._cell_starts[slot] - (np.cumsum(counts) - counts), counts)
        pair_goal = first + np.arange(total)
        squared = ((points[pair_point] - self._goals[pair_goal]) ** 2).sum(axis=1)
        return pair_point, pair_goal, squared

    def near(self, points: np.ndarray) -> np.ndarray:
        """Whether each finite point ``(n, dim)`` is within ``radius`` of a seen goal."""
        pair_point, _, squared = self._pairs(points)
        near = np.zeros(len(points), dtype=bool)
        near[pair_point[squared <= self.radius**2]] = True
        return near

    def nearest(self, points: np.ndarray) -> np.ndarray:
        """Row in the ``goals`` given of each finite point's ``(n, dim)`` nearest seen goal,
        where one lies within ``radius`` (the nearest in the neighbouring cells is then the
        nearest of all, since every state beyond them is farther than ``radius``); -1 for
        the other points."""
        pair_point, pair_goal, squared = self._pairs(points)
        within = squared <= self.radius**2
        pair_point, pair_goal, squared = pair_point[within], pair_goal[within], squared[within]
        order = np.lexsort((squared, pair_point))  # each point's pairs, nearest first
        pair_point, pair_goal = pair_point[order], pair_goal[order]
        first = np.ones(len(pair_point), dtype=bool)
        first[1:] = pair_point[1:] != pair_point[:-1]
        index = np.full(len(points), -1, dtype=np.int64)
        index[pair_point[first]] = self._order[pair_goal[first]]
        return index


class SeenStates:
    """Whether points lie within ``radius`` of a set of seen goals, and which is nearest.

    :param goals: ``(m, goal_dim)`` achieved goals of seen states
    :param radius: the largest distance to a seen state; default :data:`RADIUS_FACTOR`
        times the median nearest-neighbour distance among the kept states
    :param max_states: at most this many distinct states are kept (drawn uniformly)
    :param seed: seed of that draw
    :raises ValueError: for fewer than 2 distinct finite states, or a radius that is not
        positive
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
        # repeats (an agent pressed against a wall, at rest) would shrink the radius
        goals = np.unique(goals[np.isfinite(goals).all(axis=1)], axis=0)
        if len(goals) < 2:
            raise ValueError(f"need at least 2 distinct finite seen states, got {len(goals)}")
        rng = np.random.default_rng(seed)
        if len(goals) > max_states:
            goals = goals[rng.choice(len(goals), size=max_states, replace=False)]
        self.goals = goals
        self._minus_twice_goals_t = -2.0 * goals.T
        self._goal_norms = (goals * goals).sum(axis=1)[None, :]
        if radius is None:
            radius = RADIUS_FACTOR * float(np.median(self._nearest(goals, exclude_self=True)[0]))
        if not radius > 0:
            raise ValueError(f"radius must be > 0, got {radius}")
        self.radius = float(radius)
        #: cells as wide as the radius, then ever coarser ones for the nearest seen state
        #: of points farther away; only those that compare fewer states than all
        self.cell_indexes: list[CellIndex] = []
        width = self.radius
        while goals.shape[1] <= CELL_INDEX_MAX_DIM:
            index = CellIndex(goals, width)
            if index.mean_candidates >= len(goals) / 4:  # comparing all is as fast
                break
            self.cell_indexes.append(index)
            width *= COARSER_CELLS

    @property
    def cell_index(self) -> CellIndex | None:
        """The index whose cells are as wide as the radius (None: comparing all pairs)."""
        return self.cell_indexes[0] if self.cell_indexes else None

    def _nearest(
        self, points: np.ndarray, exclude_self: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Distance of each point ``(n, goal_dim)`` to its nearest seen goal and that
        goal's index, by matrix products (``|p - g|^2 = |p|^2 - 2 p.g + |g|^2``, minimised
        over ``g``) in float64 (float32 cancels away distances far below the coordinates)
        on row chunks."""
        nearest = np.empty(len(points))
        index = np.empty(len(points), dtype=np.int64)
        for start in range(0, len(points), NEAREST_CHUNK):
            chunk = points[start : start + NEAREST_CHUNK]
            squared = chunk @ self._minus_twice_goals_t + self._goal_norms
            if exclude_self:
                rows = np.arange(len(chunk))
                squared[rows, start + rows] = np.inf
            best = squared.argmin(axis=1)
            index[start : start + NEAREST_CHUNK] = best
            nearest[start : start + NEAREST_CHUNK] = np.take_along_axis(
                squared, best[:, None], axis=1
            )[:, 0] + (chunk * chunk).sum(1)
        return np.sqrt(np.maximum(nearest, 0.0)), index

    def nearest(self, points: np.ndarray) -> np.ndarray:
        """The seen goal nearest to each finite point ``(..., goal_dim)``: a projection onto
        the seen states (the state-space counterpart of a VAE's decode-then-encode).
        The cell indexes answer for the points with a seen state within their cells'
        width, from the finest on; only the rest are compared with every state."""
        points = np.asarray(points, dtype=float)
        flat = points.reshape(-1, self.goals.shape[1])
        return self.goals[self.nearest_index(flat)].reshape(points.shape)

    def nearest_index(self, points: np.ndarray, use_index: bool = True) -> np.ndarray:
        """Row in :attr:`goals` of the nearest seen goal of each finite point
        ``(n, goal_dim)``; ``use_index=False`` compares every point with every state (the
        plain path that the :class:`CellIndex` one agrees with).

        :raises ValueError: for another shape, or NaN or infinite points
        """
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != self.goals.shape[1]:
            raise ValueError(
                f"points must have shape (n, {self.goals.shape[1]}), got {points.shape}"
            )
        if not np.isfinite(points).all():
            raise ValueError("cannot move NaN or infinite points onto the seen states")
        index = np.full(len(points), -1, dtype=np.int64)
        for cells in self.cell_indexes if use_index else []:
            far = np.flatnonzero(index < 0)
            index[far] = cells.nearest(points[far])
        far = np.flatnonzero(index < 0)
        if len(far):
            index[far] = self._nearest(points[far])[1]
        return index

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Whether each point ``(..., goal_dim)`` is within ``radius`` of a seen goal."""
        return self._near(points, self.cell_index)

    def near_all_pairs(self, points: np.ndarray) -> np.ndarray:
        """The same test, comparing every point with every seen state (the plain path
        that :class:`CellIndex` agrees with)."""
        return self._near(points, None)

    def _near(self, points: np.ndarray, index: CellIndex | None) -> np.ndarray:
        points = np.asarray(points, dtype=float)
        flat = points.reshape(-1, self.goals.shape[1])
        finite = np.isfinite(flat).all(axis=1)
        near = np.zeros(len(flat), dtype=bool)
        if index is not None:
            near[finite] = index.near(flat[finite])
        else:
            near[finite] = self._nearest(flat[finite])[0] <= self.radius
        return near.reshape(points.shape[:-1])
