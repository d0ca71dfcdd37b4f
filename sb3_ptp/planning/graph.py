"""Graph search over seen states (Search on the Replay Buffer, Eysenbach et al. 2019).

Nodes are states the agent has seen (its replay buffer, or any given set); an edge
``i -> j`` weighs the steps the policy needs from ``i`` to ``j`` by its own value
(``ValueAdapter.steps``), plus ``waypoint_steps`` for the waypoint it reaches, and edges
longer than ``max_edge_steps`` are cut, since values are least trustworthy far away. All
pairwise steps are computed once, in batched value passes, and all-pairs shortest paths
once (Floyd-Warshall); each query then costs two passes (start to every node, every node
to the goal). A query that leaves edges out (after failures) runs one single-source
search from the start instead (:func:`shortest_paths_from`).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from sb3_ptp.common.validation import is_whole_number
from sb3_ptp.planning.follow import REACH_STEPS
from sb3_ptp.planning.values import StepsFunction

if TYPE_CHECKING:
    from sb3_ptp.planning.problem import PlanningProblem

PointFunction = Callable[[np.ndarray], np.ndarray]
#: which segments ``sources -> targets`` to leave out; the two ``(..., d)`` arrays broadcast
#: against each other (``(a, 1, d), (1, b, d) -> (a, b)``: every source with every target)
SegmentCut = Callable[[np.ndarray, np.ndarray], np.ndarray]
#: value rows per batched call while the pairwise steps are computed
CHUNK_ROWS = 32_768


#: how a graph draws its nodes from the seen states: spread over them and centred in the
#: states each stands for, spread over them, or uniformly
NODE_DRAWS = ("centred", "spread", "uniform")


def farthest_points(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of up to ``n`` of ``points`` spread over them (farthest-point sampling: from
    a random first one, each next point is the one farthest from those chosen), fewer
    where fewer distinct points remain (no point twice).

    :raises ValueError: for no points or ``n < 1``
    """
    if len(points) == 0 or n < 1:
        raise ValueError(f"farthest_points needs points and n >= 1, got {len(points)} and {n}")
    chosen = [int(rng.integers(len(points)))]
    nearest = np.linalg.norm(points - points[chosen[0]], axis=1)
    while len(chosen) < n and nearest.max() > 0:
        chosen.append(int(np.argmax(nearest)))
        nearest = np.minimum(nearest, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return np.array(chosen)


def centred_points(points: np.ndarray, chosen: np.ndarray) -> np.ndarray:
    """Each of the ``chosen`` indices moved to the point nearest the mean of the points
    nearer to it than to any other chosen one (one Lloyd step, kept on ``points``).

    Farthest points lie on the edge of the data (against a maze's walls); the centre of
    the points a node stands for lies inside it, and is still a point of the data. The
    returned indices are distinct (the cells are disjoint) and as many as ``chosen``.

    :raises ValueError: if two chosen points coincide (one of them would stand for none)
    """
    centres = points[chosen]
    if len(np.unique(centres, axis=0)) < len(chosen):
        raise ValueError("centred_points needs chosen points at distinct places")
    owner = np.empty(len(points), dtype=int)
    rows = max(1, CHUNK_ROWS // len(chosen))
    for lo in range(0, len(points), rows):
        offsets = points[lo : lo + rows, None] - centres[None]
        owner[lo : lo + rows] = np.argmin(np.linalg.norm(offsets, axis=-1), axis=1)
    counts = np.bincount(owner, minlength=len(chosen))
    sums = np.zeros_like(centres)
    np.add.at(sums, owner, points)
    means = sums / counts[:, None]
    off_mean = np.linalg.norm(points - means[owner], axis=1)
    order = np.lexsort((off_mean, owner))
    first = np.searchsorted(owner[order], np.arange(len(chosen)))
    return order[first]


def all_pairs_shortest_paths(steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Floyd-Warshall on an ``(n, n)`` matrix of edge steps (``inf``: no edge).

    :return: the shortest path steps ``(n, n)`` and the next node on each path ``(n, n)``
        (-1 where there is none)
    """
    n = len(steps)
    distance = np.array(steps, dtype=float)
    np.fill_diagonal(distance, 0.0)
    after = np.where(np.isfinite(distance), np.arange(n)[None, :], -1)
    for k in range(n):
        through = distance[:, k, None] + distance[None, k, :]
        shorter = through < distance
        distance = np.where(shorter, through, distance)
        after = np.where(shorter, after[:, k, None], after)
    return distance, after


def shortest_paths_from(
    first_steps: np.ndarray, steps: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Shortest paths from a source outside the graph to every node (Bellman-Ford, each
    round one batched relaxation of every edge; rounds stop when nothing shortens).

    :param first_steps: ``(n,)`` steps from the source to each node (``inf``: no link)
    :param steps: ``(n, n)`` edge steps (``inf``: no edge), all >= 0
    :return: the path steps to each node ``(n,)`` and each node's predecessor on its path
        ``(n,)`` (-1: linked to the source directly, or unreachable)
    :raises ValueError: for shapes other than ``(n,)`` and ``(n, n)``, NaN or negative steps
    """
    distance = np.array(first_steps, dtype=float)
    steps = np.asarray(steps, dtype=float)
    n = len(distance)
    if distance.ndim != 1 or steps.shape != (n, n):
        raise ValueError(
            f"need first_steps (n,) and steps (n, n), got {distance.shape} and {steps.shape}"
        )
    if not ((distance >= 0).all() and (steps >= 0).all()):  # NaN compares False
        raise ValueError("steps must be >= 0 or inf (no NaN)")
    before = np.full(n, -1)
    for _ in range(n):
        through = distance[:, None] + steps
        best = np.argmin(through, axis=0)
        best_steps = through[best, np.arange(n)]
        shorter = best_steps < distance
        if not shorter.any():
            break
        distance[shorter] = best_steps[shorter]
        before[shorter] = best[shorter]
    return distance, before


def median_spacing(points: np.ndarray) -> float:
    """The median distance from each of ``points`` ``(n, dim)`` to its nearest other (all
    pairs compared: for a few hundred points)."""
    distances = np.linalg.norm(points[:, None] - points[None, :], axis=-1)
    np.fill_diagonal(distances, np.inf)
    return float(np.median(distances.min(axis=1)))


class GraphSearch:
    """Shortest paths through a graph of seen states, by the policy's own step counts.

    :param steps: the policy's steps, ``steps(observation, achieved_goal, desired_goal)
        -> (n,)`` (``ValueAdapter.steps``)
    :param states: dict with ``"observation"`` ``(m, *obs_shape)`` and ``"achieved_goal"``
        ``(m, goal_dim)`` arrays of seen states
    :param n_nodes: nodes drawn from ``states``
    :param nodes: how they are drawn: ``"centred"``: spread over the states' goals
        (:func:`farthest_points`), so that every stretch the agent passed gets nodes and
        not only the places it lingered (a replay buffer holds far more states where
        episodes end than along the way), then each moved to the middle of the states it
        stands for (:func:`centred_points`), off the edge of what was seen, where walls
        are; ``"spread"``: farthest points as drawn; or ``"uniform"`` (without
        replacement, SoRB's)
    :param max_edge_steps: edges (and the links of start and goal to the graph) longer
        than this are cut
    :param waypoint_steps: steps added for every waypoint a path passes (on each edge and
        each link from the start, after the cut): what reaching a waypoint costs beyond
        the value's count of it. A value that reads one step to every point within a
        reward threshold counts a chain of short hops as almost free, while a policy held
        to each waypoint walks all of it (``SubgoalFollower(reach_rule="stopped")``)
    :param is_valid: if given, states whose goal it rejects are left out
    :param project: if given, applied to every node's goal (e.g. a VAE projection); the
        node's observation is then made from the projected goal
    :param subgoal_to_observation: observation of a projected node goal (default: the
        goal itself)
    :param seed: seed of the node draw
    :raises ValueError: for fewer than 2 usable states, ``max_edge_steps <= 0`` or
        ``waypoint_steps`` negative or not finite
    """

    def __init__(
        self,
        steps: StepsFunction,
        states: dict[str, np.ndarray],
        n_nodes: int = 300,
        nodes: str = "centred",
        max_edge_steps: float = 25.0,
        waypoint_steps: float = 0.0,
        is_valid: PointFunction | None = None,
        project: PointFunction | None = None,
        subgoal_to_observation: PointFunction | None = None,
        seed: int | None = None,
    ) -> None:
        if not max_edge_steps > 0:
            raise ValueError(f"max_edge_steps must be > 0, got {max_edge_steps}")
        if not 0 <= waypoint_steps < np.inf:
            raise ValueError(f"waypoint_steps must be finite and >= 0, got {waypoint_steps}")
        if not (is_whole_number(n_nodes) and n_nodes >= 2):
            raise ValueError(f"n_nodes must be an integer >= 2, got {n_nodes}")
        if nodes not in NODE_DRAWS:
            raise ValueError(f"nodes must be one of {NODE_DRAWS}, got {nodes!r}")
        if not isinstance(states, dict) or not {"observation", "achieved_goal"} <= set(states):
            raise ValueError("graph states must be a dict with 'observation' and 'achieved_goal'")
        observations = np.asarray(states["observation"])
        goals = np.asarray(states["achieved_goal"], dtype=float)
        if goals.ndim != 2 or len(observations) != len(goals):
            raise ValueError(
                f"graph states: achieved_goal must be (m, goal_dim) with one observation per "
                f"row, got {goals.shape} and {observations.shape}"
            )
        keep = np.isfinite(goals).all(axis=1)
        if is_valid is not None:
            keep &= np.asarray(is_valid(goals), dtype=bool)
        observations, goals = observations[keep], goals[keep]
        if len(goals) < 2:
            raise ValueError(
                f"the graph needs at least 2 usable states, got {len(goals)} (of {len(keep)} given)"
            )
        rng = np.random.default_rng(seed)
        if nodes in ("centred", "spread"):
            chosen = farthest_points(goals, int(n_nodes), rng)
            if nodes == "centred":
                chosen = centred_points(goals, chosen)
        else:
            chosen = rng.choice(len(goals), size=min(int(n_nodes), len(goals)), replace=False)
        self.goals = goals[chosen]
        self.observations = observations[chosen]
        if project is not None:
            self.goals = np.asarray(project(self.goals), dtype=float)
            self.observations = (
                self.goals if subgoal_to_observation is None else subgoal_to_observation(self.goals)
            )
        self.steps_fn = steps
        self.max_edge_steps = float(max_edge_steps)
        self.waypoint_steps = float(waypoint_steps)
        self.edge_steps = self._pairwise_steps()
        self.distances, self._after = all_pairs_shortest_paths(self.edge_steps)

    @property
    def n_nodes(self) -> int:
        return len(self.goals)

    @property
    def nbytes(self) -> int:
        """Memory of the graph: nodes, edges, distances and next hops."""
        arrays = (self.goals, self.observations, self.edge_steps, self.distances, self._after)
        return int(sum(np.asarray(array).nbytes for array in arrays))

    def node_spacing(self) -> float:
        """The median distance from a node to its nearest other node."""
        return median_spacing(self.goals)

    def _cut(self, steps: np.ndarray) -> np.ndarray:
        return np.where(steps <= self.max_edge_steps, steps, np.inf)

    def _into_node(self, steps: np.ndarray) -> np.ndarray:
        """Weights of hops into nodes from the value's ``steps``: cut, then charged
        ``waypoint_steps`` for the waypoint each reaches."""
        return self._cut(steps) + self.waypoint_steps

    def _pairwise_steps(self) -> np.ndarray:
        """Edge weights ``i -> j`` for every pair of nodes (:meth:`_into_node`), from
        chunks of batched value calls."""
        n = self.n_nodes
        rows_from = np.repeat(np.arange(n), n)
        rows_to = np.tile(np.arange(n), n)
        steps = np.empty(n * n)
        for lo in range(0, n * n, CHUNK_ROWS):
            i, j = rows_from[lo : lo + CHUNK_ROWS], rows_to[lo : lo + CHUNK_ROWS]
            steps[lo : lo + CHUNK_ROWS] = self.steps_fn(
                self.observations[i], self.goals[i], self.goals[j]
            )
        return self._into_node(steps.reshape(n, n))

    @staticmethod
    def _nodes_between(first: int, last: int, after: np.ndarray) -> list[int]:
        path = [first]
        while path[-1] != last:
            path.append(int(after[path[-1], last]))
        return path

    def search(
        self,
        observation: dict[str, np.ndarray],
        direct_steps: float,
        cut: SegmentCut | None = None,
    ) -> tuple[np.ndarray, float, str]:
        """Waypoints from one env's state to its ``desired_goal`` through the graph.

        :param observation: one env's Dict observation (unbatched)
        :param direct_steps: the steps expected going straight to the goal
        :param cut: edges it marks (:data:`SegmentCut`), from the start, between nodes and
            to the goal, are left out of this search (which then runs
            :func:`shortest_paths_from` the start instead of using the stored paths)
        :return: the waypoints ``(m, goal_dim)`` (empty: go straight), the steps the
            path is expected to take, and why it was chosen
        """
        n = self.n_nodes
        start_obs = np.broadcast_to(observation["observation"], (n, *self.observations.shape[1:]))
        start_goal = np.broadcast_to(observation["achieved_goal"], self.goals.shape)
        goal = np.broadcast_to(observation["desired_goal"], self.goals.shape)
        to_nodes = self._into_node(np.asarray(self.steps_fn(start_obs, start_goal, self.goals)))
        from_nodes = self._cut(np.asarray(self.steps_fn(self.observations, self.goals, goal)))
        cut_edges = None
        if cut is not None:
            to_nodes = np.where(cut(start_goal, self.goals), np.inf, to_nodes)
            from_nodes = np.where(cut(self.goals, goal), np.inf, from_nodes)
            pairs = np.asarray(cut(self.goals[:, None], self.goals[None, :]), dtype=bool)
            cut_edges = np.broadcast_to(pairs, (n, n))
        if cut_edges is not None and cut_edges.any():
            reached, before = shortest_paths_from(
                to_nodes, np.where(cut_edges, np.inf, self.edge_steps)
            )
            last = int(np.argmin(reached + from_nodes))
            best = float(reached[last] + from_nodes[last])
            path = [last]
            while before[path[-1]] >= 0:
                path.append(int(before[path[-1]]))
            path.reverse()
        else:
            totals = to_nodes[:, None] + self.distances + from_nodes[None, :]
            first, last = np.unravel_index(np.argmin(totals), totals.shape)
            best = float(totals[first, last])
            if np.isfinite(best):
                path = self._nodes_between(int(first), int(last), self._after)
        empty = np.empty((0, self.goals.shape[1]))
        if not np.isfinite(best):
            return (
                empty,
                direct_steps,
                (
                    f"no path through the graph within {self.max_edge_steps:g}-step edges: "
                    "straight to the goal"
                ),
            )
        if best >= direct_steps:
            return (
                empty,
                direct_steps,
                (f"direct: {direct_steps:.1f} steps, the graph's best path {best:.1f}"),
            )
        waypoints = self.goals[path]
        return (
            waypoints,
            best,
            (
                f"graph: {len(waypoints)} waypoints, {best:.1f} steps against "
                f"{direct_steps:.1f} going straight"
            ),
        )


def default_waypoint_steps(problem: PlanningProblem) -> float:
    """What a graph charges each waypoint by default: the value's ``arrival_steps``, or
    for a value without a horizon :data:`~sb3_ptp.planning.follow.REACH_STEPS`; nothing
    where the agent's moves are unknown (with a warning)."""
    if not problem.value.has_horizon:
        return REACH_STEPS
    if problem.value.arrival_steps is None:
        warnings.warn(
            "graph: the agent's speed is unknown (no seen states with next_achieved_goal, "
            "or none of them moved), so waypoints cost nothing beyond the step counts: give "
            "the replay buffer's states (sb3_ptp.planning.replay_buffer_states) as "
            "seen_states, or GraphPlanner(waypoint_steps=...)",
            stacklevel=4,
        )
        return 0.0
    return problem.value.arrival_steps


def graph_over_seen_states(
    problem: PlanningProblem,
    n_nodes: int,
    nodes: str,
    waypoint_steps: float | None,
    seed: int,
) -> GraphSearch:
    """A :class:`GraphSearch` over the sub-goal space's seen states, by the problem's step
    counts, edges cut at its ``max_segment_steps``, each waypoint charged
    ``waypoint_steps`` (None: :func:`default_waypoint_steps`), nodes checked and projected
    as the space's sub-goals are.

    :raises ValueError: where the space has no seen states
    """
    space = problem.space
    if space.seen_states is None:
        raise ValueError(
            "graph search takes its nodes from seen states and the model has no filled replay "
            "buffer: after load, call model.load_replay_buffer, or give "
            "SubgoalSpace(seen_states=...)"
        )
    return GraphSearch(
        problem.steps,
        space.seen_states,
        n_nodes=n_nodes,
        nodes=nodes,
        max_edge_steps=problem.max_segment_steps,
        waypoint_steps=default_waypoint_steps(problem)
        if waypoint_steps is None
        else waypoint_steps,
        is_valid=space.is_valid,
        project=None if space.project is None else space.project_points,
        subgoal_to_observation=None if space.to_observation is None else space.as_observation,
        seed=seed,
    )
