"""The shortest-path oracle and the batched geometry helpers."""

import math

import gymnasium as gym
import numpy as np
import pytest

from gym_ptp import geometry


def test_validity_matches_the_spec_rectangles() -> None:
    points = np.array(
        [
            [0.0, -1.0],  # inside the U
            [0.0, 1.0],  # in the bar
            [-2.0, -1.0],  # in the left arm
            [-1.0, -1.0],  # touching the left arm's inner face: allowed
            [0.0, 2.0],  # touching the bar's top: allowed
            [3.5, 3.5],  # arena corner
            [3.6, 0.0],  # outside the arena
            [0.0, -3.0],  # below the arms' ends
        ]
    )
    np.testing.assert_array_equal(
        geometry.is_valid_state(points), [True, False, False, True, True, True, False, True]
    )
    assert geometry.is_valid_state(points.reshape(2, 4, 2)).shape == (2, 4)


def test_sampled_states_are_valid_and_inside_the_box() -> None:
    rng = np.random.default_rng(0)
    states = geometry.sample_valid_states(rng, 500, low=(-1.0, -3.0), high=(1.0, 3.0))
    assert states.shape == (500, 2) and geometry.is_valid_state(states).all()
    # The bar blocks y in (0, 2) for x in (-1, 1); both sides of it are drawn.
    assert ((states[:, 1] <= 0.0) | (states[:, 1] >= 2.0)).all()
    assert (states[:, 1] <= 0.0).any() and (states[:, 1] >= 2.0).any()


def test_straight_line_path_and_step_count() -> None:
    path = geometry.shortest_path([-3.0, 3.0], [3.0, 3.0])
    assert path.length == pytest.approx(6.0)
    assert len(path.waypoints) == 2
    assert path.min_steps() == 24  # 6 / 0.25
    assert geometry.min_steps([-3.0, 3.0], [3.0, 3.1]) == math.ceil(math.hypot(6, 0.1) / 0.25)


def test_path_round_one_corner_checked_by_hand() -> None:
    # From just below the right arm to its right side: bends at the corner (3, -3).
    start, goal = np.array([2.0, -3.4]), np.array([3.4, -2.0])
    path = geometry.shortest_path(start, goal)
    np.testing.assert_allclose(path.waypoints, [start, [3.0, -3.0], goal])
    expected = np.hypot(1.0, 0.4) + np.hypot(0.4, 1.0)
    assert path.length == pytest.approx(expected)


def test_test_task_path_goes_round_an_arm() -> None:
    path = geometry.shortest_path([0.0, -0.25], [0.0, 3.0])
    corners = {tuple(p) for p in path.waypoints[1:-1]}
    assert corners in (
        {(1.0, -3.0), (3.0, -3.0), (3.0, 2.0)},
        {(-1.0, -3.0), (-3.0, -3.0), (-3.0, 2.0)},
    )
    expected = math.hypot(1.0, 2.75) + 2.0 + 5.0 + math.hypot(3.0, 1.0)
    assert path.length == pytest.approx(expected)


def test_oracle_paths_are_collision_free() -> None:
    rng = np.random.default_rng(1)
    starts, goals = geometry.sample_valid_states(rng, 60), geometry.sample_valid_states(rng, 60)
    for start, goal in zip(starts, goals):
        path = geometry.shortest_path(start, goal)
        assert geometry.segments_free(path.waypoints[:-1], path.waypoints[1:]).all()
        dense = np.concatenate(
            [
                a + np.linspace(0, 1, 50)[:, None] * (b - a)
                for a, b in zip(path.waypoints[:-1], path.waypoints[1:])
            ]
        )
        assert geometry.is_valid_state(dense).all()
        # Never shorter than the straight line.
        assert path.length >= np.linalg.norm(goal - start) - 1e-9


def test_batched_geodesic_equals_single_paths() -> None:
    rng = np.random.default_rng(2)
    starts, goals = geometry.sample_valid_states(rng, 200), geometry.sample_valid_states(rng, 200)
    batched = geometry.geodesic_distance(starts, goals)
    single = [geometry.shortest_path(s, g).length for s, g in zip(starts, goals)]
    np.testing.assert_allclose(batched, single, rtol=1e-12)
    grid = geometry.geodesic_distance(starts.reshape(10, 20, 2), goals.reshape(10, 20, 2))
    np.testing.assert_allclose(grid.reshape(-1), batched)


def test_oracle_rejects_points_in_walls() -> None:
    with pytest.raises(ValueError, match="inside a wall"):
        geometry.shortest_path([0.0, 1.0], [0.0, 3.0])
    with pytest.raises(ValueError, match="shape"):
        geometry.geodesic_distance(np.zeros((3, 3)), np.zeros((3, 3)))


@pytest.mark.parametrize("seed", range(10))
def test_oracle_policy_solves_the_test_task_near_the_step_bound(seed: int) -> None:
    env = gym.make("ptp/PointmassUWall-Test-v0")
    obs, _ = env.reset(seed=seed)
    goal = obs["desired_goal"]
    path = geometry.shortest_path(obs["observation"], goal)
    bends = len(path.waypoints) - 2
    steps = 0
    while not np.allclose(obs["observation"], goal, atol=1e-5):
        obs, _, _, truncated, info = env.step(geometry.oracle_action(obs["observation"], goal))
        steps += 1
        assert not truncated
    assert info["is_success"]
    # The bound counts path length only; each bend can cost at most one extra step.
    assert path.min_steps() <= steps <= path.min_steps() + bends


def test_long_horizon_pairs_are_at_least_as_long_as_asked() -> None:
    rng = np.random.default_rng(0)
    starts, goals = geometry.sample_long_horizon_pairs(rng, 200, 9.0)
    assert starts.shape == goals.shape == (200, 2)
    assert geometry.is_valid_state(starts).all() and geometry.is_valid_state(goals).all()
    assert (geometry.geodesic_distance(starts, goals) >= 9.0).all()
    start = np.array([0.0, -0.25])
    fixed, goals = geometry.sample_long_horizon_pairs(rng, 20, 9.0, start=start)
    np.testing.assert_array_equal(fixed, np.tile(start, (20, 1)))
    assert (geometry.geodesic_distance(fixed, goals) >= 9.0).all()
    with pytest.raises(ValueError, match="shorter min_length"):
        geometry.sample_long_horizon_pairs(rng, 5, 30.0)
    with pytest.raises(ValueError, match="min_length"):
        geometry.sample_long_horizon_pairs(rng, 5, -1.0)
