"""Graph search over seen states: shortest paths on the oracle's distances, fallbacks to
the direct goal, and bad input."""

import numpy as np
import pytest

from gym_ptp import geometry
from sb3_ptp.planning import GraphSearch, all_pairs_shortest_paths, shortest_paths_from
from sb3_ptp.planning.graph import centred_points, farthest_points


def free_segment_steps(observation, achieved_goal, desired_goal):
    """Oracle edge steps: the straight distance at full speed where no wall is in the way,
    ``inf`` where one is."""
    steps = np.linalg.norm(desired_goal - achieved_goal, axis=-1) / geometry.MAX_STEP
    free = geometry.segments_free(achieved_goal, desired_goal)
    return np.where(free, np.maximum(steps, 1.0), np.inf)


@pytest.fixture(scope="module")
def states():
    positions = geometry.sample_valid_states(np.random.default_rng(0), 400)
    return {"observation": positions, "achieved_goal": positions}


def test_all_pairs_shortest_paths_on_a_small_graph() -> None:
    inf = np.inf
    edges = np.array(
        [
            [0.0, 1.0, 10.0, inf],
            [inf, 0.0, 2.0, inf],
            [inf, inf, 0.0, 3.0],
            [inf, inf, inf, 0.0],
        ]
    )
    distance, after = all_pairs_shortest_paths(edges)
    assert distance[0, 3] == 6.0 and distance[0, 2] == 3.0
    assert after[0, 3] == 1 and after[1, 3] == 2 and after[2, 3] == 3
    assert np.isinf(distance[3, 0]) and after[3, 0] == -1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_single_source_search_agrees_with_floyd_warshall(seed: int) -> None:
    """Bellman-Ford from a source outside the graph finds the lengths Floyd-Warshall
    does, and its predecessors spell paths of those lengths."""
    rng = np.random.default_rng(seed)
    n = 60
    steps = np.where(rng.random((n, n)) < 0.15, rng.uniform(0.5, 5.0, (n, n)), np.inf)
    first = np.where(rng.random(n) < 0.1, rng.uniform(0.5, 5.0, n), np.inf)
    reached, before = shortest_paths_from(first, steps)
    distance, _ = all_pairs_shortest_paths(steps)
    np.testing.assert_allclose(reached, np.min(first[:, None] + distance, axis=0))
    for node in np.flatnonzero(np.isfinite(reached)):
        path = [int(node)]
        while before[path[-1]] >= 0:
            path.append(int(before[path[-1]]))
        length = first[path[-1]] + sum(steps[a, b] for b, a in zip(path, path[1:]))
        assert length == pytest.approx(reached[node])


@pytest.mark.parametrize(
    "first, steps, match",
    [
        (np.zeros(3), np.zeros((3, 2)), "shape|steps"),
        (np.zeros((3, 1)), np.zeros((3, 3)), "steps"),
        (np.array([0.0, np.nan, 1.0]), np.zeros((3, 3)), "NaN"),
        (np.zeros(3), -np.ones((3, 3)), ">= 0"),
    ],
)
def test_single_source_search_refuses_bad_input(first, steps, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        shortest_paths_from(first, steps)


def test_spread_nodes_cover_what_was_seen_where_uniform_ones_follow_the_crowd() -> None:
    """A buffer with most of its states where episodes ended (here 95% in one corner) and
    a few along the way: farthest-point nodes cover the whole stretch, so every part of
    it has a node near; uniformly drawn ones sit in the crowd."""
    rng = np.random.default_rng(0)
    crowd = rng.normal([0.0, 0.0], 0.05, (1900, 2))
    stretch = np.column_stack([np.linspace(0.0, 10.0, 100), np.zeros(100)])
    points = np.concatenate([crowd, stretch])
    spread = points[farthest_points(points, 30, np.random.default_rng(1))]
    uniform = points[np.random.default_rng(1).choice(len(points), 30, replace=False)]

    def farthest_gap(nodes: np.ndarray) -> float:
        """The distance from the worst-covered point of the stretch to its nearest node."""
        return float(np.linalg.norm(stretch[:, None] - nodes[None], axis=-1).min(1).max())

    assert farthest_gap(spread) < 0.6 < 3.0 < farthest_gap(uniform)
    assert len(np.unique(farthest_points(points, 30, rng), axis=0)) == 30
    assert len(farthest_points(points[:5], 30, rng)) == 5  # no more nodes than points
    repeated = np.repeat(points[:3], 10, axis=0)  # 3 distinct places, 30 states
    chosen = repeated[farthest_points(repeated, 8, rng)]
    assert len(chosen) == 3 and len(np.unique(chosen, axis=0)) == 3  # no place twice
    with pytest.raises(ValueError, match="n >= 1"):
        farthest_points(points, 0, rng)


def test_centred_nodes_leave_the_edge_of_what_was_seen_and_keep_covering_it() -> None:
    """States seen along a corridor 1 wide (``y`` in ``[0, 1]``, walls on both sides):
    farthest points sit against the walls; centred ones move into the corridor, stay
    seen states, distinct, one per farthest point, and still cover its length."""
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(0.0, 10.0, 5000), rng.uniform(0.0, 1.0, 5000)])
    farthest = farthest_points(points, 20, np.random.default_rng(1))
    centred = centred_points(points, farthest)

    def wall_clearance(nodes: np.ndarray) -> float:
        return float(np.minimum(nodes[:, 1], 1.0 - nodes[:, 1]).mean())

    assert wall_clearance(points[farthest]) < 0.1
    assert wall_clearance(points[centred]) > 0.2
    assert len(np.unique(centred)) == len(farthest) == 20
    along = np.linspace(0.0, 10.0, 101)[:, None]
    assert np.abs(along - points[centred][None, :, 0]).min(axis=1).max() < 1.5
    one = centred_points(points, farthest[:1])  # one node stands for all: the middle
    np.testing.assert_allclose(points[one[0]], points.mean(axis=0), atol=0.05)
    with pytest.raises(ValueError, match="distinct places"):
        centred_points(points, np.array([0, 3, 3]))


@pytest.mark.parametrize("nodes", ["centred", "spread", "uniform"])
def test_either_node_draw_finds_the_way_round_the_wall(states, nodes: str) -> None:
    graph = GraphSearch(
        free_segment_steps, states, n_nodes=400, nodes=nodes, max_edge_steps=12, seed=0
    )
    start, goal = np.array([-3.0, -3.0]), np.array([3.0, -3.0])
    observation = {"observation": start, "achieved_goal": start, "desired_goal": goal}
    waypoints, steps, _ = graph.search(observation, direct_steps=np.inf)
    assert len(waypoints) and np.isfinite(steps)
    chain = np.concatenate([start[None], waypoints, goal[None]])
    assert geometry.segments_free(chain[:-1], chain[1:]).all()


def test_shortest_path_goes_round_the_wall(states) -> None:
    graph = GraphSearch(free_segment_steps, states, n_nodes=400, max_edge_steps=12, seed=0)
    start, goal = np.array([0.0, -0.3]), np.array([0.0, 3.0])  # inside the U, above the bar
    observation = {"observation": start, "achieved_goal": start, "desired_goal": goal}
    waypoints, steps, reason = graph.search(observation, direct_steps=np.inf)
    assert reason.startswith("graph")
    chain = np.vstack([start, waypoints, goal])
    assert geometry.segments_free(chain[:-1], chain[1:]).all()  # never through a wall
    assert geometry.is_valid_state(waypoints).all()
    length = np.linalg.norm(np.diff(chain, axis=0), axis=1).sum()
    assert steps == pytest.approx(length / geometry.MAX_STEP)
    shortest = geometry.geodesic_distance(start, goal)
    assert shortest <= length <= 1.1 * shortest  # 400 random nodes: within 10%


def thresholded_steps(observation, achieved_goal, desired_goal):
    """A sparse-reward value's steps: one to every point within the 1.0 success threshold,
    from the threshold on beyond it (``inf`` through walls)."""
    distance = np.linalg.norm(desired_goal - achieved_goal, axis=-1)
    steps = np.maximum(1.0, 1.0 + (distance - 1.0) / geometry.MAX_STEP)
    return np.where(geometry.segments_free(achieved_goal, desired_goal), steps, np.inf)


def test_waypoint_steps_charge_the_hops_a_thresholded_value_calls_free(states) -> None:
    """Uncharged, a value that reads one step to everything within its threshold makes a
    path of many short hops that it counts at a fraction of the steps walking them takes;
    charged what each waypoint costs beyond that count (threshold / step length), the path
    has few waypoints and its expected steps are the walk's."""
    start, goal = np.array([0.0, -0.3]), np.array([0.0, 3.0])
    observation = {"observation": start, "achieved_goal": start, "desired_goal": goal}

    def path(waypoint_steps: float) -> tuple[np.ndarray, float, float]:
        graph = GraphSearch(
            thresholded_steps,
            states,
            n_nodes=400,
            max_edge_steps=40,
            waypoint_steps=waypoint_steps,
            seed=0,
        )
        waypoints, steps, _ = graph.search(observation, direct_steps=np.inf)
        chain = np.vstack([start, waypoints, goal])
        assert geometry.segments_free(chain[:-1], chain[1:]).all()
        walk = np.linalg.norm(np.diff(chain, axis=0), axis=1).sum() / geometry.MAX_STEP
        return waypoints, steps, walk

    hops, counted, walked = path(0.0)
    assert counted < 0.5 * walked  # the short hops look almost free
    charged, steps, walk = path(1.0 / geometry.MAX_STEP)
    assert len(charged) < len(hops) / 2
    assert steps == pytest.approx(walk, rel=0.02)
    assert walk <= 1.1 * geometry.geodesic_distance(start, goal) / geometry.MAX_STEP


def test_cut_edges_are_left_out_of_one_search(states) -> None:
    """Cutting every edge into the left of the arena sends the path round the right, for
    that search only."""
    graph = GraphSearch(free_segment_steps, states, n_nodes=400, max_edge_steps=12, seed=0)
    start, goal = np.array([0.0, -0.3]), np.array([0.0, 3.0])
    observation = {"observation": start, "achieved_goal": start, "desired_goal": goal}

    def cut_left(sources, targets):
        return targets[..., 0] < -1.0

    stored = graph.distances.copy()
    waypoints, _, _ = graph.search(observation, direct_steps=np.inf, cut=cut_left)
    assert (waypoints[:, 0] >= -1.0).all() and (waypoints[:, 0] > 3.0).any()
    np.testing.assert_array_equal(graph.distances, stored)  # the stored paths are kept
    uncut, _, _ = graph.search(observation, direct_steps=np.inf)
    if (uncut[:, 0] >= -1.0).all():  # round the right anyway: the cut changes nothing
        np.testing.assert_array_equal(uncut, waypoints)
    assert graph.search(observation, np.inf, cut=cut_left)[0].tolist() == waypoints.tolist()


def test_cut_edges_into_the_goal_are_left_out(states) -> None:
    """The shortest path reaches the goal from its right; cutting every edge into the goal
    from the right makes the last waypoint lie left of it."""
    graph = GraphSearch(free_segment_steps, states, n_nodes=400, max_edge_steps=12, seed=0)
    start, goal = np.array([0.0, -0.3]), np.array([0.0, 3.0])
    observation = {"observation": start, "achieved_goal": start, "desired_goal": goal}

    def cut_from_right(sources, targets):
        return (sources[..., 0] > 0.0) & (np.linalg.norm(targets - goal, axis=-1) < 1e-9)

    uncut, _, _ = graph.search(observation, direct_steps=np.inf)
    assert uncut[-1, 0] > 0.0
    waypoints, _, _ = graph.search(observation, direct_steps=np.inf, cut=cut_from_right)
    assert len(waypoints) and waypoints[-1, 0] <= 0.0


def test_direct_goal_when_it_is_faster(states) -> None:
    graph = GraphSearch(free_segment_steps, states, n_nodes=100, max_edge_steps=12, seed=0)
    start, goal = np.array([-3.0, 3.0]), np.array([-2.0, 3.0])
    observation = {"observation": start, "achieved_goal": start, "desired_goal": goal}
    waypoints, steps, reason = graph.search(observation, direct_steps=4.0)
    assert len(waypoints) == 0 and steps == 4.0 and reason.startswith("direct")


def test_no_path_falls_back_to_the_direct_goal() -> None:
    left = np.array([[-3.3, -2.0], [-3.4, -1.0]])
    observation = {
        "observation": np.array([-3.3, -2.5]),
        "achieved_goal": np.array([-3.3, -2.5]),
        "desired_goal": np.array([3.3, -2.0]),
    }
    graph = GraphSearch(
        free_segment_steps,
        {"observation": left, "achieved_goal": left},
        max_edge_steps=8,
        seed=0,
    )
    waypoints, steps, reason = graph.search(observation, direct_steps=99.0)
    assert len(waypoints) == 0 and steps == 99.0
    assert "no path through the graph" in reason


def test_nodes_memory_and_validity(states) -> None:
    inside = np.array([[0.0, 1.0], [2.0, -1.0]])
    mixed = {
        "observation": np.vstack([states["observation"][:50], inside]),
        "achieved_goal": np.vstack([states["achieved_goal"][:50], inside]),
    }
    graph = GraphSearch(
        free_segment_steps, mixed, n_nodes=100, is_valid=geometry.is_valid_state, seed=0
    )
    assert graph.n_nodes == 50 and geometry.is_valid_state(graph.goals).all()
    assert graph.nbytes >= graph.distances.nbytes + graph.edge_steps.nbytes
    assert (graph.edge_steps[np.isfinite(graph.edge_steps)] <= graph.max_edge_steps).all()


def test_projection_applies_to_every_node(states) -> None:
    graph = GraphSearch(
        free_segment_steps, states, n_nodes=30, project=lambda x: np.round(x * 2) / 2, seed=0
    )
    np.testing.assert_array_equal(graph.goals, np.round(graph.goals * 2) / 2)
    np.testing.assert_array_equal(graph.observations, graph.goals)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(max_edge_steps=0.0), "max_edge_steps"),
        (dict(max_edge_steps=-1.0), "max_edge_steps"),
        (dict(n_nodes=1), "n_nodes"),
        (dict(n_nodes=float("nan")), "n_nodes"),
        (dict(n_nodes="300"), "n_nodes"),
        (dict(nodes="random"), "nodes"),
        (dict(waypoint_steps=-1.0), "waypoint_steps"),
        (dict(waypoint_steps=np.inf), "waypoint_steps"),
    ],
)
def test_bad_parameters(states, kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        GraphSearch(free_segment_steps, states, **kwargs)


def test_too_few_states() -> None:
    one = np.zeros((1, 2))
    with pytest.raises(ValueError, match="at least 2 usable states"):
        GraphSearch(free_segment_steps, {"observation": one, "achieved_goal": one})
    with pytest.raises(ValueError, match="'observation' and 'achieved_goal'"):
        GraphSearch(free_segment_steps, {"achieved_goal": one})


def test_node_spacing_is_the_median_nearest_neighbour_distance() -> None:
    grid = np.stack(np.meshgrid(np.arange(4.0), np.arange(3.0) * 0.5), -1).reshape(-1, 2)
    states = {"observation": grid, "achieved_goal": grid}
    graph = GraphSearch(
        lambda o, a, d: np.linalg.norm(d - a, axis=-1), states, n_nodes=12, max_edge_steps=9
    )
    assert graph.node_spacing() == pytest.approx(0.5)  # rows 0.5 apart, columns 1.0
