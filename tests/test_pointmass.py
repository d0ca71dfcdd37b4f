"""Pointmass U-wall: kinematics, task distributions, images and rewards."""

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.vec_env import DummyVecEnv

from gym_ptp import geometry
from gym_ptp.envs.pointmass import (
    SUCCESS_DISTANCE,
    TEST_GOAL_HIGH,
    TEST_GOAL_LOW,
    TEST_START_HIGH,
    TEST_START_LOW,
    PointmassUWallEnv,
    PointmassUWallImageEnv,
)

actions = st.lists(st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)), min_size=1, max_size=60)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), action_sequence=actions)
def test_random_actions_never_enter_walls_or_leave_the_arena(seed, action_sequence) -> None:
    env = PointmassUWallEnv()
    obs, _ = env.reset(seed=seed)
    previous = obs["observation"]
    for action in action_sequence:
        obs, *_ = env.step(np.array(action))
        position = obs["observation"]
        assert geometry.is_valid_state(position), position
        assert np.linalg.norm(position - previous) <= geometry.MAX_STEP + 1e-6
        previous = position


@settings(max_examples=200, deadline=None)
@given(
    start=st.tuples(st.floats(-3.5, 3.5), st.floats(-3.5, 3.5)),
    direction=st.floats(0, 2 * np.pi),
)
def test_moves_near_walls_slide_and_never_tunnel(start, direction) -> None:
    if not geometry.is_valid_state(np.array(start)):
        return
    x, y = start
    for _ in range(40):  # push in one direction long enough to reach any wall
        nx, ny = geometry.move(x, y, 0.25 * math.cos(direction), 0.25 * math.sin(direction))
        assert geometry.is_valid_state(np.array([nx, ny]))
        # Sliding keeps old and new on the free side of the face met, so even the
        # straight chord between them never crosses a wall.
        assert geometry.segments_free(np.array([x, y]), np.array([nx, ny]))
        x, y = nx, ny


@settings(max_examples=300, deadline=None)
@given(
    start=st.tuples(st.floats(-3.5, 3.5), st.floats(-3.5, 3.5)),
    delta=st.tuples(st.floats(-0.25, 0.25), st.floats(-0.25, 0.25)),
)
def test_unobstructed_moves_are_exact_and_no_move_overshoots(start, delta) -> None:
    if not geometry.is_valid_state(np.array(start)):
        return
    end = np.add(start, delta)
    moved = np.array(geometry.move(*start, *delta))
    if geometry.is_valid_state(end) and geometry.segments_free(np.array(start), end):
        np.testing.assert_allclose(moved, end, atol=1e-12)  # nothing sticks in free space
    assert np.linalg.norm(moved - start) <= np.linalg.norm(delta) + 1e-12


def test_disc_slides_along_a_wall_instead_of_sticking() -> None:
    # Just left of the left arm's outer face (x = -3), pushing right and up.
    x, y = geometry.move(-3.1, -1.0, 0.2, 0.1)
    assert x == pytest.approx(-3.0) and y == pytest.approx(-0.9)
    # Along the face itself, moving straight up is unobstructed.
    assert geometry.move(-3.0, -1.0, 0.0, 0.25) == (-3.0, -0.75)
    # Into the concave corner inside the U (x=1 face, y=0 face): stops at the corner.
    assert geometry.move(0.9, -0.1, 0.2, 0.2) == (1.0, 0.0)


def test_arena_border_holds() -> None:
    assert geometry.move(3.4, 3.4, 0.25, 0.25) == (3.5, 3.5)
    assert geometry.move(-3.45, 0.0, -0.25, 0.0) == (-3.5, 0.0)


def test_action_is_scaled_to_at_most_a_quarter_unit() -> None:
    env = PointmassUWallEnv()
    env.reset(options={"state": [3.0, 3.0], "goal": [0.0, 3.0]})
    obs, *_ = env.step(np.array([-1.0, 0.0]))
    np.testing.assert_allclose(obs["observation"], [2.75, 3.0], atol=1e-6)
    obs, *_ = env.step(np.array([-1.0, -1.0]))  # diagonal moves are capped at 0.25 too
    assert np.linalg.norm(obs["observation"] - [2.75, 3.0]) == pytest.approx(0.25, abs=1e-6)


@pytest.mark.parametrize("env_class", [PointmassUWallEnv, PointmassUWallImageEnv])
def test_test_task_resets_fall_in_the_spec_boxes(env_class) -> None:
    env = env_class(task="test")
    for seed in range(50):
        env.reset(seed=seed)
        start, goal = env._position, env._goal
        assert TEST_START_LOW[0] <= start[0] <= TEST_START_HIGH[0]
        assert TEST_START_LOW[1] <= start[1] < TEST_START_HIGH[1]
        assert np.all(goal >= TEST_GOAL_LOW) and np.all(goal <= TEST_GOAL_HIGH)
        assert geometry.is_valid_state(start) and geometry.is_valid_state(goal)


@pytest.mark.parametrize("env_class", [PointmassUWallEnv, PointmassUWallImageEnv])
@pytest.mark.parametrize("min_length", [8.0, 11.0])
def test_long_task_pairs_have_long_shortest_paths(env_class, min_length: float) -> None:
    env = env_class(task="long", min_path_length=min_length)
    pairs = []
    for seed in range(30):
        env.reset(seed=seed)
        pairs.append((env._position.copy(), env._goal.copy()))
    starts, goals = map(np.array, zip(*pairs))
    assert (geometry.geodesic_distance(starts, goals) >= min_length).all()
    assert len({tuple(start) for start in starts}) == 30  # seeded, not one fixed pair
    env.reset(seed=3)
    again = env._position.copy()
    env.reset(seed=3)
    np.testing.assert_array_equal(env._position, again)
    # Only the missing end is drawn, and it keeps the path long.
    env.reset(seed=0, options={"state": [0.0, -0.25]})
    assert geometry.geodesic_distance(env._position, env._goal) >= min_length
    np.testing.assert_allclose(env._position, [0.0, -0.25])


def test_long_task_rejects_impossible_lengths() -> None:
    with pytest.raises(ValueError, match="min_path_length"):
        PointmassUWallEnv(task="long", min_path_length=20.0)
    env = PointmassUWallEnv(task="long", min_path_length=12.0)
    with pytest.raises(ValueError, match="shorter min_length"):
        env.reset(seed=0, options={"state": [-2.0, 3.0]})  # no goal lies 12 away from there


def test_train_resets_cover_the_valid_arena() -> None:
    env = PointmassUWallEnv()
    starts = []
    for seed in range(400):
        obs, _ = env.reset(seed=seed)
        starts.append(obs["observation"])
    starts = np.array(starts)
    assert geometry.is_valid_state(starts).all()
    # Every quadrant and the inside of the U are visited.
    assert (starts[:, 0] < -1).any() and (starts[:, 0] > 1).any()
    assert (starts[:, 1] < -3).any() and (starts[:, 1] > 2).any()
    inside_u = (np.abs(starts[:, 0]) < 1) & (starts[:, 1] < 0) & (starts[:, 1] > -3)
    assert inside_u.any()


@pytest.mark.parametrize(
    "options, message",
    [
        ({"state": [0.0, 1.0]}, "inside a wall"),
        ({"goal": [-2.0, -1.0]}, "inside a wall"),
        ({"state": [3.9, 0.0]}, "outside the arena"),
        ({"goal": [0.0, 0.0, 0.0]}, "shape"),
        ({"state": [np.nan, 0.0]}, "inside a wall or outside"),
        ({"start": [0.0, -1.0]}, "unknown reset options"),
    ],
)
def test_bad_reset_options_raise_naming_the_point(options, message) -> None:
    env = PointmassUWallEnv()
    with pytest.raises(ValueError, match=message):
        env.reset(options=options)
    env.reset(seed=0)  # still usable


def test_reset_options_set_start_and_goal() -> None:
    env = PointmassUWallImageEnv()
    obs, info = env.reset(options={"state": [0.0, -0.25], "goal": [3.0, 3.0]})
    np.testing.assert_array_equal(info["state_observation"], [0.0, -0.25])
    np.testing.assert_array_equal(info["state_desired_goal"], [3.0, 3.0])
    np.testing.assert_array_equal(env.goal_positions(obs["desired_goal"]), [3.0, 3.0])


def test_step_before_reset_raises_clearly() -> None:
    with pytest.raises(RuntimeError, match="reset"):
        PointmassUWallEnv().step(np.zeros(2))


def test_complex_actions_are_rejected() -> None:
    env = PointmassUWallEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="real"):
        env.step(np.array([1 + 5j, 0]))


def test_impossible_sampling_box_raises() -> None:
    with pytest.raises(ValueError, match="no valid positions"):
        geometry.sample_valid_states(np.random.default_rng(0), 5, (-0.5, 0.5), (0.5, 1.5))


def test_sparse_and_dense_rewards() -> None:
    env = PointmassUWallEnv(reward_type="sparse")
    goals = np.array([[0.0, 3.0], [0.0, 3.0]])
    achieved = np.array([[0.0, 3.0 - SUCCESS_DISTANCE + 0.01], [0.0, 3.0 - SUCCESS_DISTANCE]])
    np.testing.assert_array_equal(env.compute_reward(achieved, goals, None), [0.0, -1.0])
    dense = PointmassUWallEnv(reward_type="dense")
    np.testing.assert_allclose(dense.compute_reward(achieved, goals, None), [-0.99, -1.0])


def _pixel_centroid_to_position(image: np.ndarray) -> np.ndarray:
    blue = (image[..., 2] > 200) & (image[..., 0] < 50) & (image[..., 1] < 50)
    rows, cols = np.nonzero(blue)
    pixel = 8.0 / image.shape[0]
    return np.array([-4.0 + (cols.mean() + 0.5) * pixel, 4.0 - (rows.mean() + 0.5) * pixel])


@pytest.mark.parametrize("image_size", [48, 84])
def test_drawn_point_matches_the_true_position_within_one_pixel(image_size) -> None:
    env = PointmassUWallImageEnv(image_size=image_size)
    pixel = 8.0 / image_size
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        for image, position in (
            (obs["observation"], info["state_observation"]),
            (obs["desired_goal"], info["state_desired_goal"]),
        ):
            assert image.shape == (image_size, image_size, 3) and image.dtype == np.uint8
            error = np.abs(_pixel_centroid_to_position(image) - position)
            assert np.all(error <= pixel), (position, error)


def test_observation_images_hide_the_goal_but_the_view_shows_it() -> None:
    env = PointmassUWallImageEnv(render_mode="rgb_array")
    obs, _ = env.reset(options={"state": [-3.0, -3.0], "goal": [3.0, 3.0]})
    green = (obs["observation"][..., 1] > 150) & (obs["observation"][..., 0] < 100)
    assert not green.any()
    view = env.render()
    assert view.shape == (480, 480, 3)
    assert ((view[..., 1] > 150) & (view[..., 0] < 100) & (view[..., 2] < 100)).any()


def test_walls_are_drawn_where_the_geometry_puts_them() -> None:
    env = PointmassUWallImageEnv()
    obs, _ = env.reset(options={"state": [-3.5, -3.5], "goal": [3.5, 3.5]})
    image = obs["observation"]
    rows, cols = np.mgrid[0:48, 0:48]
    x, y = -4 + (cols + 0.5) / 6, 4 - (rows + 0.5) / 6
    dark = image.max(axis=-1) < 60
    in_wall = np.zeros_like(dark)
    for x0, x1, y0, y1 in geometry.WALL_SEGMENTS:
        in_wall |= (x > x0 - 0.5) & (x < x1 + 0.5) & (y > y0 - 0.5) & (y < y1 + 0.5)
    assert (dark == in_wall).mean() > 0.98


def test_her_relabelled_image_rewards_equal_true_position_rewards() -> None:
    """SB3's HER only passes goal images to compute_reward; the reward must still be
    the true-position reward of the relabelled goal."""
    vec_env = DummyVecEnv([lambda: gym.make("ptp/PointmassUWall-Image-v0")])
    buffer = HerReplayBuffer(
        400,
        vec_env.observation_space,
        vec_env.action_space,
        env=vec_env,
        n_sampled_goal=4,
        goal_selection_strategy="future",
    )
    image_to_position: dict[bytes, np.ndarray] = {}
    obs = vec_env.reset()
    for _ in range(300):
        action = np.random.default_rng(len(image_to_position)).uniform(-1, 1, (1, 2))
        next_obs, reward, done, infos = vec_env.step(action)
        info = infos[0]
        stored_next = (
            info["terminal_observation"] if done[0] else {k: v[0] for k, v in next_obs.items()}
        )
        # Positions looked up by exact image, independently of the stamp decoder.
        image_to_position[stored_next["achieved_goal"].tobytes()] = info["state_achieved_goal"]
        image_to_position[stored_next["desired_goal"].tobytes()] = info["state_desired_goal"]
        # As SB3's off-policy loop does: store the terminal observation, not the reset one.
        buffer.add(obs, {k: v[None] for k, v in stored_next.items()}, action, reward, done, infos)
        obs = next_obs
    samples = buffer.sample(256)
    achieved = samples.next_observations["achieved_goal"].numpy().astype(np.uint8)
    desired = samples.observations["desired_goal"].numpy().astype(np.uint8)
    achieved = achieved.transpose(0, 2, 3, 1) if achieved.shape[1] == 3 else achieved
    desired = desired.transpose(0, 2, 3, 1) if desired.shape[1] == 3 else desired
    true_a = np.stack([image_to_position[a.tobytes()] for a in achieved])
    missing = sum(d.tobytes() not in image_to_position for d in desired)
    assert missing == 0, f"{missing} goal images were never produced by the env"
    true_d = np.stack([image_to_position[d.tobytes()] for d in desired])
    expected = -np.linalg.norm(true_a.astype(np.float64) - true_d, axis=-1)
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], expected, rtol=1e-6, atol=1e-6)
    # Relabelled goals really were drawn: far more distinct goals than the 3 episode goals.
    assert len({d.tobytes() for d in desired}) > 10


def test_sb3_her_relabelled_rewards_survive_vec_transpose_image() -> None:
    """SB3 transposes image observations to channel-first before its HER buffer calls
    compute_reward; the stamped true positions must survive that."""
    from stable_baselines3 import SAC

    model = SAC(
        "MultiInputPolicy",
        gym.make("ptp/PointmassUWall-Image-v0"),
        replay_buffer_class=HerReplayBuffer,
        learning_starts=110,
        buffer_size=400,
        batch_size=8,
        policy_kwargs={"net_arch": [16]},
        seed=0,
    )
    assert type(model.get_env()).__name__ == "VecTransposeImage"
    model.learn(120)
    buffer = model.replay_buffer
    samples = buffer.sample(32)
    achieved = samples.next_observations["achieved_goal"].numpy().astype(np.uint8)
    desired = samples.observations["desired_goal"].numpy().astype(np.uint8)
    assert achieved.shape[1:] == (3, 48, 48)
    env = PointmassUWallImageEnv()
    expected = env.compute_reward(achieved.transpose(0, 2, 3, 1), desired.transpose(0, 2, 3, 1))
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], expected, rtol=1e-6)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"task": "eval"}, "task"),
        ({"reward_type": "l2"}, "reward_type"),
        ({"render_mode": "human"}, "render_mode"),
        ({"image_size": 4}, "image_size"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        PointmassUWallImageEnv(**kwargs)
