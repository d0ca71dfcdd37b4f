"""Geometry of the pointmass U-wall (paper A.1, SPEC.md): walls, validity, motion, oracle.

Everything is expressed for the disc's centre: the walls are inflated by the disc radius
(0.5) into three axis-aligned rectangles whose *open* interiors are forbidden, and the
arena shrinks to ``[-3.5, 3.5]^2``. Touching a wall (being on a rectangle's boundary) is
allowed, so the disc can slide along walls.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

ARENA_HALF_WIDTH = 4.0
POINT_RADIUS = 0.5
ARENA_LOW = -ARENA_HALF_WIDTH + POINT_RADIUS
ARENA_HIGH = ARENA_HALF_WIDTH - POINT_RADIUS
MAX_STEP = 0.25

# Wall centre lines (x0, x1, y0, y1); each segment is 1.0 thick.
WALL_THICKNESS = 1.0
WALL_SEGMENTS: tuple[tuple[float, float, float, float], ...] = (
    (-2.0, -2.0, -2.0, 1.0),  # left arm
    (2.0, 2.0, -2.0, 1.0),  # right arm
    (-2.0, 2.0, 1.0, 1.0),  # bar
)
# Forbidden open rectangles (x_min, x_max, y_min, y_max) for the disc's centre.
_INFLATE = WALL_THICKNESS / 2 + POINT_RADIUS
FORBIDDEN_BOXES: tuple[tuple[float, float, float, float], ...] = tuple(
    (x0 - _INFLATE, x1 + _INFLATE, y0 - _INFLATE, y1 + _INFLATE) for x0, x1, y0, y1 in WALL_SEGMENTS
)
_BOXES = np.array(FORBIDDEN_BOXES)
# Convex corners of the forbidden region: the only places where shortest paths bend.
CORNERS = np.array([(-3.0, -3.0), (-1.0, -3.0), (1.0, -3.0), (3.0, -3.0), (3.0, 2.0), (-3.0, 2.0)])


def is_valid_state(points: np.ndarray) -> np.ndarray:
    """Whether each centre in ``points`` (shape ``(..., 2)``) is inside the arena and
    outside every wall."""
    points = np.asarray(points, dtype=np.float64)
    if points.shape[-1:] != (2,):
        raise ValueError(f"points must have shape (..., 2), got {points.shape}")
    x, y = points[..., 0, None], points[..., 1, None]
    inside_wall = (
        (x > _BOXES[:, 0]) & (x < _BOXES[:, 1]) & (y > _BOXES[:, 2]) & (y < _BOXES[:, 3])
    ).any(axis=-1)
    in_arena = (points >= ARENA_LOW).all(axis=-1) & (points <= ARENA_HIGH).all(axis=-1)
    return in_arena & ~inside_wall & np.isfinite(points).all(axis=-1)


def sample_valid_states(
    rng: np.random.Generator,
    n: int,
    low: tuple[float, float] = (ARENA_LOW, ARENA_LOW),
    high: tuple[float, float] = (ARENA_HIGH, ARENA_HIGH),
) -> np.ndarray:
    """Draw ``n`` centres uniformly from the valid part of the box ``[low, high]``
    (rejection sampling), shape ``(n, 2)``."""
    samples = np.empty((0, 2))
    for _ in range(1000):
        if len(samples) >= n:
            return samples[:n]
        candidates = rng.uniform(low, high, size=(2 * (n - len(samples)) + 8, 2))
        samples = np.concatenate([samples, candidates[is_valid_state(candidates)]])
    if len(samples) >= n:
        return samples[:n]
    raise ValueError(f"the box [{low}, {high}] has (almost) no valid positions to sample")


def _slab_interval(p: float, d: float, lo: float, hi: float) -> tuple[float, float] | None:
    """Fractions of the move ``p + t d`` spent strictly inside ``(lo, hi)`` along one axis:
    ``(t_in, t_out)``, infinite when the move is parallel and inside, None when never."""
    if d != 0.0:
        t0, t1 = (lo - p) / d, (hi - p) / d
        return (t0, t1) if t0 <= t1 else (t1, t0)
    if lo < p < hi:
        return -math.inf, math.inf
    return None


def _first_contact(x: float, y: float, dx: float, dy: float) -> tuple[float, int, float]:
    """Earliest fraction ``t`` of the move ``(dx, dy)`` at which the centre would enter a
    wall's open interior, the axis of the face it meets (0: x, 1: y) and that face's
    coordinate; ``(1.0, -1, nan)`` when the whole move is free."""
    best_t, best_axis, best_face = 1.0, -1, math.nan
    for x_min, x_max, y_min, y_max in FORBIDDEN_BOXES:
        x_slab = _slab_interval(x, dx, x_min, x_max)
        y_slab = _slab_interval(y, dy, y_min, y_max) if x_slab else None
        if y_slab is None:
            continue
        (tx0, tx1), (ty0, ty1) = x_slab, y_slab
        t_enter, t_exit = max(tx0, ty0), min(tx1, ty1)
        if t_enter < t_exit and t_exit > 0.0 and t_enter < best_t:
            best_t = max(t_enter, 0.0)
            if tx0 >= ty0:
                best_axis, best_face = 0, x_min if dx > 0 else x_max
            else:
                best_axis, best_face = 1, y_min if dy > 0 else y_max
    return best_t, best_axis, best_face


def move(x: float, y: float, dx: float, dy: float) -> tuple[float, float]:
    """Move the centre from ``(x, y)`` by ``(dx, dy)`` without ever entering a wall.

    The straight move stops at the first wall face it meets; the rest of the move is
    projected onto that face (sliding) and swept again, so the disc neither tunnels
    through walls nor sticks to them. Finally the centre is kept inside the arena.
    """
    for _ in range(3):
        if dx == 0.0 and dy == 0.0:
            break
        t, axis, face = _first_contact(x, y, dx, dy)
        if axis < 0:
            x, y = x + dx, y + dy
            break
        if axis == 0:
            x, y = face, y + t * dy
            dx, dy = 0.0, (1.0 - t) * dy
        else:
            x, y = x + t * dx, face
            dx, dy = (1.0 - t) * dx, 0.0
    return min(max(x, ARENA_LOW), ARENA_HIGH), min(max(y, ARENA_LOW), ARENA_HIGH)


def step(x: float, y: float, ax: float, ay: float) -> tuple[float, float]:
    """The centre after one env step from ``(x, y)`` under the action ``(ax, ay)`` in
    ``[-1, 1]^2``: the action times ``MAX_STEP``, cut to ``MAX_STEP`` long (SPEC.md: "up
    to 0.25 units in any direction"), then :func:`move`."""
    dx, dy = ax * MAX_STEP, ay * MAX_STEP
    norm = math.sqrt(dx * dx + dy * dy)
    if norm > MAX_STEP:
        dx, dy = dx * MAX_STEP / norm, dy * MAX_STEP / norm
    return move(x, y, dx, dy)


def segments_free(starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Whether each straight segment ``starts[i] -> ends[i]`` avoids every wall's open
    interior (Liang-Barsky clipping against each rectangle), shape ``(...)``."""
    starts, ends = np.asarray(starts, dtype=np.float64), np.asarray(ends, dtype=np.float64)
    d = ends - starts
    free = np.ones(np.broadcast_shapes(starts.shape, ends.shape)[:-1], dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for x_min, x_max, y_min, y_max in FORBIDDEN_BOXES:
            t_lo = np.zeros(free.shape)
            t_hi = np.ones(free.shape)
            for axis, (lo, hi) in enumerate(((x_min, x_max), (y_min, y_max))):
                p, dp = starts[..., axis], d[..., axis]
                t0, t1 = (lo - p) / dp, (hi - p) / dp
                moving = dp != 0.0
                t_lo = np.where(moving, np.maximum(t_lo, np.minimum(t0, t1)), t_lo)
                t_hi = np.where(moving, np.minimum(t_hi, np.maximum(t0, t1)), t_hi)
                # A segment parallel to this axis overlaps the box only if strictly inside.
                outside = ~moving & ~((p > lo) & (p < hi))
                t_hi = np.where(outside, -1.0, t_hi)
            # The clipped part is inside the open box iff it has positive length and its
            # midpoint is strictly interior (a chord of a convex box either crosses the
            # interior or runs along one face).
            mid = starts + ((t_lo + t_hi) / 2)[..., None] * d
            strictly_inside = (
                (mid[..., 0] > x_min)
                & (mid[..., 0] < x_max)
                & (mid[..., 1] > y_min)
                & (mid[..., 1] < y_max)
            )
            free &= ~((t_hi > t_lo) & strictly_inside)
    return free


def _corner_distances() -> np.ndarray:
    """All-pairs shortest path lengths between the convex corners (Floyd-Warshall)."""
    n = len(CORNERS)
    a, b = np.repeat(CORNERS, n, axis=0), np.tile(CORNERS, (n, 1))
    visible = segments_free(a, b).reshape(n, n)
    dist = np.where(visible, np.linalg.norm(CORNERS[:, None] - CORNERS[None], axis=-1), np.inf)
    for k in range(n):
        dist = np.minimum(dist, dist[:, k, None] + dist[None, k, :])
    return dist


_CORNER_DIST = _corner_distances()


def _check_points(name: str, points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.shape[-1:] != (2,):
        raise ValueError(f"{name} must have shape (..., 2), got {points.shape}")
    if not is_valid_state(points).all():
        bad = points.reshape(-1, 2)[~is_valid_state(points.reshape(-1, 2))][0]
        raise ValueError(f"{name} contains a point inside a wall or outside the arena: {bad}")
    return points


def geodesic_distance(starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Exact length of the shortest collision-free path between valid centres,
    batched over the leading dimensions (visibility graph over the wall corners)."""
    starts, goals = _check_points("starts", starts), _check_points("goals", goals)
    starts, goals = np.broadcast_arrays(starts, goals)
    s, g = starts[..., None, :], goals[..., None, :]
    to_corner = np.where(segments_free(s, CORNERS), np.linalg.norm(s - CORNERS, axis=-1), np.inf)
    from_corner = np.where(segments_free(g, CORNERS), np.linalg.norm(g - CORNERS, axis=-1), np.inf)
    via_corners = (to_corner[..., :, None] + _CORNER_DIST + from_corner[..., None, :]).min(
        axis=(-2, -1)
    )
    direct = np.where(segments_free(starts, goals), np.linalg.norm(starts - goals, axis=-1), np.inf)
    return np.minimum(direct, via_corners)


@dataclass(frozen=True)
class ShortestPath:
    """The optimal path between two centres: waypoints from start to goal and length."""

    waypoints: np.ndarray
    length: float

    def min_steps(self, max_step: float = MAX_STEP) -> int:
        """Lower bound on the env steps of any trajectory along the path's length; it is
        attained by a path without bends and within one step per bend otherwise."""
        return math.ceil(self.length / max_step - 1e-9)


def shortest_path(start: np.ndarray, goal: np.ndarray) -> ShortestPath:
    """Dijkstra on the visibility graph {start, corners, goal}."""
    start = _check_points("start", np.asarray(start).reshape(2))
    goal = _check_points("goal", np.asarray(goal).reshape(2))
    nodes = np.vstack([start, CORNERS, goal])
    n = len(nodes)
    a, b = np.repeat(nodes, n, axis=0), np.tile(nodes, (n, 1))
    visible = segments_free(a, b).reshape(n, n)
    lengths = np.linalg.norm(nodes[:, None] - nodes[None], axis=-1)
    best, previous = [math.inf] * n, [-1] * n
    best[0] = 0.0
    queue = [(0.0, 0)]
    while queue:
        d, i = heapq.heappop(queue)
        if d > best[i]:
            continue
        for j in range(n):
            if j != i and visible[i, j] and d + lengths[i, j] < best[j]:
                best[j], previous[j] = d + lengths[i, j], i
                heapq.heappush(queue, (best[j], j))
    path, node = [n - 1], n - 1
    while node != 0:
        node = previous[node]
        path.append(node)
    return ShortestPath(waypoints=nodes[path[::-1]].copy(), length=float(best[-1]))


def sample_long_horizon_pairs(
    rng: np.random.Generator,
    n: int,
    min_length: float,
    start: np.ndarray | None = None,
    goal: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``n`` start and goal pairs, each uniform over valid positions, whose shortest
    path is at least ``min_length`` long (rejection sampling on the exact geodesic).

    :param start: if given, every pair starts there (only goals are drawn)
    :param goal: if given, every pair ends there (only starts are drawn)
    :return: starts and goals, each ``(n, 2)``
    :raises ValueError: if no such pairs turn up (``min_length`` too long for the arena,
        or for the given start or goal)
    """
    if not min_length >= 0:
        raise ValueError(f"min_length must be >= 0, got {min_length}")
    starts, goals = np.empty((0, 2)), np.empty((0, 2))
    batch = max(64, 8 * n)
    for _ in range(200):
        if len(starts) >= n:
            break
        s = sample_valid_states(rng, batch) if start is None else np.tile(start, (batch, 1))
        g = sample_valid_states(rng, batch) if goal is None else np.tile(goal, (batch, 1))
        keep = geodesic_distance(s, g) >= min_length
        starts, goals = np.concatenate([starts, s[keep]]), np.concatenate([goals, g[keep]])
    if len(starts) < n:
        raise ValueError(
            f"found {len(starts)} of {n} valid start and goal pairs with a shortest path of at "
            f"least {min_length} in {200 * batch} draws: ask for a shorter min_length"
        )
    return starts[:n], goals[:n]


def min_steps(start: np.ndarray, goal: np.ndarray, max_step: float = MAX_STEP) -> int:
    """Minimum number of env steps between two centres (see ``ShortestPath.min_steps``)."""
    return shortest_path(start, goal).min_steps(max_step)


def oracle_action(position: np.ndarray, goal: np.ndarray, max_step: float = MAX_STEP) -> np.ndarray:
    """Expert action of the pointmass: head for the next waypoint of the shortest path,
    arriving exactly when it is within one step. Returns an action in ``[-1, 1]^2``."""
    path = shortest_path(position, goal)
    offset = path.waypoints[1] - path.waypoints[0]
    distance = float(np.linalg.norm(offset))
    if distance <= max_step:
        return (offset / max_step).astype(np.float32)
    return (offset / distance).astype(np.float32)
