"""Sawyer push and reach (paper A.2): API conventions, physics sanity, images, expert."""

from __future__ import annotations

import pickle
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from stable_baselines3 import SAC, HerReplayBuffer

import gym_ptp  # noqa: F401  (registers the ids)
from gym_ptp.envs import sawyer_push
from gym_ptp.envs.sawyer_push import (
    AREA_HIGH,
    AREA_LOW,
    FINGER_HALF_LENGTH,
    FINGER_INNER,
    FINGER_OUTER,
    HAND_HEIGHT,
    HAND_QUAT,
    PENETRATION_TOLERANCE,
    PUCK_HALF_HEIGHT,
    PUCK_WALL_TOLERANCE,
    SawyerPushAndReachEnv,
    SawyerPushAndReachImageEnv,
    overlapping,
)
from gym_ptp.envs.sawyer_scripted import scripted_action

STATE_IDS = ["ptp/SawyerPushAndReach-v0", "ptp/SawyerPushAndReach-Test-v0"]
IMAGE_IDS = ["ptp/SawyerPushAndReach-Image-v0", "ptp/SawyerPushAndReach-Image-Test-v0"]
ALL_IDS = STATE_IDS + IMAGE_IDS
HAND_GEOMS = ("rightclaw_it", "rightpad_geom", "leftclaw_it", "leftpad_geom")


def hand_tilt_degrees(env: SawyerPushAndReachEnv) -> float:
    """Angle between the hand's orientation and pointing straight down."""
    cosine = min(1.0, abs(float(env.data.xquat[env._hand] @ HAND_QUAT)))
    return float(np.degrees(2.0 * np.arccos(cosine)))


def true_state(info: dict, obs: dict) -> np.ndarray:
    return info.get("state_observation", obs["observation"])


def true_goal(info: dict, obs: dict) -> np.ndarray:
    return info.get("state_desired_goal", obs["desired_goal"])


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_registered_episode_length_and_spaces(env_id: str) -> None:
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == 100
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    unwrapped = env.unwrapped
    assert unwrapped.frame_skip == 50
    assert isinstance(unwrapped.model, mujoco.MjModel)
    assert isinstance(unwrapped.data, mujoco.MjData)
    for key in (
        "hand_distance",
        "puck_distance",
        "hand_and_puck_distance",
        "is_success",
        "is_success_0.06",
        "is_success_0.08",
        "is_success_0.12",
        "physics_unstable",
    ):
        assert key in info
    assert info["hand_and_puck_distance"] == pytest.approx(
        info["hand_distance"] + info["puck_distance"]
    )
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_seeded_determinism(env_id: str) -> None:
    runs = []
    for _ in range(2):
        env = gym.make(env_id)
        env.action_space.seed(7)
        obs, _ = env.reset(seed=11)
        trajectory = [obs]
        for _ in range(15):
            obs, *_ = env.step(env.action_space.sample())
            trajectory.append(obs)
        runs.append(trajectory)
        env.close()
    for first, second in zip(*runs, strict=True):
        for key in first:
            np.testing.assert_array_equal(first[key], second[key])


def test_test_task_starts_in_opposite_corners_with_swapped_goals() -> None:
    env = SawyerPushAndReachEnv(task="test")
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        state, goal = obs["observation"], obs["desired_goal"]
        assert 0.15 <= state[0] <= 0.2 and 0.65 <= state[1] <= 0.7
        assert -0.15 <= state[2] <= -0.1 and 0.55 <= state[3] <= 0.6
        np.testing.assert_allclose(goal, state[[2, 3, 0, 1]], atol=1e-6)


def test_train_task_starts_puck_near_hand_and_goals_apart() -> None:
    env = SawyerPushAndReachEnv(task="train")
    env.reset(seed=0)
    starts = env.sample_starts(500)
    gaps = np.linalg.norm(starts[:, :2] - starts[:, 2:], axis=1)
    assert np.all(gaps <= 0.075 + 1e-6)
    goals = env.sample_goal_positions(500)
    for states in (starts, goals):
        assert np.all(states >= np.tile(AREA_LOW, 2) - 1e-6)
        assert np.all(states <= np.tile(AREA_HIGH, 2) + 1e-6)
        assert not np.any(overlapping(states[:, :2], states[:, 2:]))


@pytest.mark.parametrize("env_cls", [SawyerPushAndReachEnv, SawyerPushAndReachImageEnv])
@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
def test_batched_rewards_equal_per_sample(env_cls: type, reward_type: str) -> None:
    env = env_cls(reward_type=reward_type)
    env.reset(seed=0)
    achieved = env.sample_goals(6).reshape(2, 3, *env.observation_space["desired_goal"].shape)
    desired = env.sample_goals(6).reshape(achieved.shape)
    desired[0, 0] = achieved[0, 0]  # one exact hit, so the sparse reward is not all -1
    infos = np.array([[{}] * 3] * 2)
    batched = env.compute_reward(achieved, desired, infos)
    assert batched.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            assert batched[i, j] == env.compute_reward(achieved[i, j], desired[i, j], {})
    assert batched[0, 0] == 0.0


@pytest.mark.parametrize("env_cls", [SawyerPushAndReachEnv, SawyerPushAndReachImageEnv])
@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
def test_step_reward_matches_compute_reward(env_cls: type, reward_type: str) -> None:
    env = env_cls(reward_type=reward_type)
    env.reset(seed=1)
    env.action_space.seed(1)
    for _ in range(20):
        obs, reward, *_, info = env.step(env.action_space.sample())
        # Bit for bit: relabelled rewards must equal the rewards the env returned.
        assert reward == float(env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        assert -reward == info["hand_and_puck_distance"] or reward_type == "sparse"
        if env_cls is SawyerPushAndReachImageEnv:
            np.testing.assert_array_equal(
                env.goal_positions(obs["achieved_goal"]), info["state_achieved_goal"]
            )
            # Channel-first batches, as SB3 stores images after VecTransposeImage.
            first = np.moveaxis(np.stack([obs["achieved_goal"]] * 2), -1, -3)
            goal = np.moveaxis(np.stack([obs["desired_goal"]] * 2), -1, -3)
            np.testing.assert_array_equal(env.compute_reward(first, goal, None), [reward] * 2)


def test_scripted_expert_solves_the_test_task() -> None:
    env = gym.make("ptp/SawyerPushAndReach-Test-v0")
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(
                scripted_action(obs["observation"], obs["desired_goal"])
            )
            done = terminated or truncated
        assert info["is_success"], f"seed {seed}: {info}"


def _random_rollouts(episodes: int) -> None:
    env = SawyerPushAndReachEnv(task="train")
    rng = np.random.default_rng(0)
    hand_geoms = {env.model.geom(name).id for name in HAND_GEOMS}
    puck_geom = env.model.geom("puck").id
    for episode in range(episodes):
        env.reset(seed=episode)
        # Alternate smooth and bang-bang random actions: the latter jam the puck hardest.
        for _ in range(100):
            action = rng.uniform(-1, 1, 2)
            if episode % 2:
                action = np.sign(action)
            obs, _, _, truncated, info = env.step(action)
            puck = env.data.xpos[env._puck]
            assert not truncated and not info["physics_unstable"]
            assert np.all(np.isfinite(env.data.qpos))
            assert np.all(puck[:2] >= AREA_LOW - 1e-3) and np.all(puck[:2] <= AREA_HIGH + 1e-3)
            assert abs(puck[2] - PUCK_HALF_HEIGHT) < 0.005
            assert abs(env.data.xpos[env._hand][2] - HAND_HEIGHT) < 0.005
            assert hand_tilt_degrees(env) < 5.0
            for contact in env.data.contact[: env.data.ncon]:
                pair = {int(contact.geom1), int(contact.geom2)}
                if puck_geom in pair and pair & hand_geoms:
                    assert contact.dist > -0.003  # touching the hand, never inside it
            assert env.observation_space.contains(obs)


# Start (hand x, hand y, puck x, puck y) and action pushing the puck into each wall and
# each corner and holding it there.
JAM_CASES = {
    "right wall": ([0.0, 0.6, 0.08, 0.6], (1.0, 0.0)),
    "left wall": ([0.0, 0.6, -0.08, 0.6], (-1.0, 0.0)),
    "far wall": ([0.0, 0.52, 0.0, 0.6], (0.0, 1.0)),
    "near wall": ([0.0, 0.68, 0.0, 0.6], (0.0, -1.0)),
    **{
        f"corner {sx:+.0f} {sy:+.0f}": (
            [0.1 * sx, 0.6, 0.15 * sx, 0.6 + 0.05 * sy],
            (sx, sy),
        )
        for sx in (1.0, -1.0)
        for sy in (1.0, -1.0)
    },
}


@pytest.mark.parametrize("case", sorted(JAM_CASES))
def test_pushing_into_walls_and_corners_keeps_hand_upright(case: str) -> None:
    start, action = JAM_CASES[case]
    env, checker = SawyerPushAndReachEnv(), SawyerPushAndReachEnv()
    env.reset(options={"state": start})
    for step in range(50):
        obs, _, _, truncated, info = env.step(np.array(action))
        hand, puck = env.data.xpos[env._hand], env.data.xpos[env._puck]
        assert not truncated and not info["physics_unstable"]
        assert hand_tilt_degrees(env) < 2.5, f"step {step}"
        assert abs(hand[2] - HAND_HEIGHT) < 0.0025, f"step {step}"
        assert np.all(puck[:2] >= AREA_LOW - PUCK_WALL_TOLERANCE)
        assert np.all(puck[:2] <= AREA_HIGH + PUCK_WALL_TOLERANCE)
        assert not overlapping(hand[:2], puck[:2], -PENETRATION_TOLERANCE)
        assert env.observation_space.contains(obs), f"step {step}: {obs}"
        if step >= 40:  # jammed: every reached state is a valid start and goal
            state = obs["observation"]
            checker.reset(options={"state": state, "goal": state})
    # The puck did get to the wall(s) it was pushed at.
    for axis, direction in enumerate(action):
        if direction:
            edge = AREA_HIGH[axis] if direction > 0 else AREA_LOW[axis]
            assert abs(env.data.xpos[env._puck][axis] - edge) < 1e-3


def test_finger_footprint_matches_the_model() -> None:
    env = SawyerPushAndReachEnv()
    env.reset(options={"state": [0.0, 0.6, 0.15, 0.6]})
    hand = env.data.xpos[env._hand]
    for name in HAND_GEOMS:
        geom = env.model.geom(name).id
        half = np.abs(env.data.geom_xmat[geom].reshape(3, 3)) @ env.model.geom_size[geom]
        centre = env.data.geom_xpos[geom] - hand
        assert half[0] == pytest.approx(FINGER_HALF_LENGTH, abs=1e-4)
        assert abs(centre[1]) - half[1] >= FINGER_INNER - 1e-4
        assert abs(centre[1]) + half[1] <= FINGER_OUTER + 1e-4
    # The puck rim may sink into the gap between the fingers without touching them.
    assert not overlapping(np.array([0.0, 0.6]), np.array([0.0525, 0.6]))
    assert overlapping(np.array([0.0, 0.6]), np.array([0.05, 0.6]))
    assert overlapping(np.array([0.0, 0.6]), np.array([0.0, 0.66]))
    assert not overlapping(np.array([0.0, 0.6]), np.array([0.0, 0.664]))


def test_reset_accepts_states_just_outside_the_area() -> None:
    env = SawyerPushAndReachEnv()
    obs, _ = env.reset(options={"state": [0.0, 0.705, 0.2005, 0.6]})
    assert env.observation_space.contains(obs)
    # A puck given inside the walls' give is placed on the area's edge, at rest.
    assert obs["observation"][2] == pytest.approx(AREA_HIGH[0], abs=1e-6)
    assert obs["observation"][1] == pytest.approx(0.705, abs=1e-5)
    obs, _, _, truncated, _ = env.step(np.zeros(2))
    assert not truncated and abs(obs["observation"][2] - AREA_HIGH[0]) < 1e-4
    with pytest.raises(ValueError, match="0.203"):
        env.reset(options={"state": [0.0, 0.6, 0.203, 0.6]})
    with pytest.raises(ValueError, match="0.215"):
        env.reset(options={"goal": [0.215, 0.6, 0.0, 0.6]})


def test_puck_stays_in_area_under_random_actions() -> None:
    _random_rollouts(episodes=12)


@pytest.mark.slow
def test_puck_stays_in_area_under_random_actions_long() -> None:
    _random_rollouts(episodes=300)


def _project(
    model: mujoco.MjModel, data: mujoco.MjData, point: np.ndarray, size: int
) -> np.ndarray:
    """Pixel (column, row) of a world point in the observation camera."""
    camera = model.camera("observation").id
    rotation = data.cam_xmat[camera].reshape(3, 3)
    local = rotation.T @ (point - data.cam_xpos[camera])
    focal = size / 2 / np.tan(np.radians(model.cam_fovy[camera]) / 2)
    return np.array(
        [size / 2 + focal * local[0] / -local[2], size / 2 - focal * local[1] / -local[2]]
    )


def _centroid(mask: np.ndarray) -> np.ndarray:
    rows, columns = np.nonzero(mask)
    assert rows.size > 0
    return np.array([columns.mean() + 0.5, rows.mean() + 0.5])


@pytest.mark.parametrize("image_size", [48, 84])
def test_images_show_hand_and_puck_where_the_state_says(image_size: int) -> None:
    env = SawyerPushAndReachImageEnv(image_size=image_size)
    env.reset(seed=0)
    states = env.sample_valid_states(6)
    tolerance = 0.04 * image_size  # two pixels at 48, a puck radius is about three
    for state in states:
        obs, info = env.reset(options={"state": state})
        image = obs["observation"].astype(int)
        red, green, blue = image[..., 0], image[..., 1], image[..., 2]
        puck_pixels = (blue > 120) & (blue > red + 60) & (blue > green + 60)
        hand_pixels = (green > 100) & (green > red + 50) & (green > blue + 50)
        s = info["state_observation"]
        puck_at = _project(
            env.model, env.data, np.array([s[2], s[3], PUCK_HALF_HEIGHT]), image_size
        )
        # The gripper body hides the pads' upper half: aim at the middle of the lower one.
        hand_at = _project(
            env.model, env.data, np.array([s[0], s[1], HAND_HEIGHT - 0.03]), image_size
        )
        assert np.linalg.norm(_centroid(puck_pixels) - puck_at) < tolerance
        assert np.linalg.norm(_centroid(hand_pixels) - hand_at) < tolerance


def test_goal_image_is_the_image_of_the_goal_state() -> None:
    env = SawyerPushAndReachImageEnv()
    obs, info = env.reset(seed=2)
    goal = info["state_desired_goal"]
    again, again_info = env.reset(options={"state": goal, "goal": goal})
    np.testing.assert_array_equal(again["observation"], obs["desired_goal"])
    assert again_info["is_success"] and again_info["hand_and_puck_distance"] < 1e-6
    assert not np.array_equal(obs["observation"], obs["desired_goal"])


@pytest.mark.parametrize("env_id", [STATE_IDS[0], IMAGE_IDS[0]])
def test_pickle_round_trip_continues_identically(env_id: str) -> None:
    env = gym.make(env_id).unwrapped
    env.reset(seed=5)
    for _ in range(3):
        env.step(np.array([0.5, -0.3]))
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(3):
        first, second = env.step(np.array([-1.0, 1.0])), copy.step(np.array([-1.0, 1.0]))
        for key in first[0]:
            np.testing.assert_allclose(first[0][key], second[0][key], atol=1e-5)


def test_out_of_range_actions_are_clipped() -> None:
    env = SawyerPushAndReachEnv()
    env.reset(seed=4)
    clipped = env.step(np.array([5.0, -3.0]))[0]
    env.reset(seed=4)
    unit = env.step(np.array([1.0, -1.0]))[0]
    np.testing.assert_array_equal(clipped["observation"], unit["observation"])


def test_instability_truncates_with_a_flag(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to ./MUJOCO_LOG.TXT
    env = SawyerPushAndReachEnv()
    env.reset(seed=0)
    env.data.qvel[env._puck_qvel : env._puck_qvel + 3] = 1e12
    obs, _, terminated, truncated, info = env.step(np.zeros(2))
    assert truncated and info["physics_unstable"] and not terminated
    assert all(np.all(np.isfinite(value)) for value in obs.values())
    assert env.observation_space.contains(obs)
    # The env recovers: a reset gives a clean simulation again.
    obs, info = env.reset(seed=0)
    assert not info["physics_unstable"] and env.observation_space.contains(obs)
    for _ in range(3):
        obs, _, _, truncated, info = env.step(np.array([0.5, -0.5]))
        assert not truncated and not info["physics_unstable"]
        assert env.observation_space.contains(obs)


def test_hand_leaving_its_weld_is_flagged_unstable() -> None:
    env = SawyerPushAndReachEnv()
    env.reset(seed=0)
    env.data.eq_active[0] = 0  # a failed weld: the arm swings freely
    env.data.qvel[env._arm_dofs[0]] = 3.0
    obs, _, _, truncated, info = env.step(np.zeros(2))
    assert truncated and info["physics_unstable"]
    assert env.observation_space.contains(obs)
    _, info = env.reset(seed=0)
    assert not env.step(np.zeros(2))[3]


def test_non_finite_state_is_unstable() -> None:
    env = SawyerPushAndReachEnv()
    env.reset(seed=0)
    assert not env._unstable()
    env.data.qvel[env._arm_dofs[2]] = np.nan
    assert env._unstable()


def test_step_before_reset_raises() -> None:
    with pytest.raises(RuntimeError, match="reset"):
        SawyerPushAndReachEnv().step(np.zeros(2))


def test_impossible_sampling_requests_raise(monkeypatch: pytest.MonkeyPatch) -> None:
    env = SawyerPushAndReachEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="non-negative"):
        env.sample_valid_states(-1)
    assert env.sample_starts(0).shape == (0, 4)
    monkeypatch.setattr(sawyer_push, "MAX_SAMPLING_ROUNDS", 20)
    monkeypatch.setattr(sawyer_push, "TRAIN_PUCK_DISTANCE", 0.01)  # always in the hand
    with pytest.raises(RuntimeError, match="start states"):
        env.sample_starts(3)
    monkeypatch.setattr(sawyer_push, "START_CLEARANCE", 1.0)  # nowhere far enough
    with pytest.raises(RuntimeError, match="valid states"):
        env.sample_valid_states(3)


@pytest.mark.parametrize(
    "action", [np.array([np.nan, 0.0]), np.array([0.0, np.inf]), np.zeros(3), "left", [[0, 0]]]
)
def test_bad_actions_raise(action: object) -> None:
    env = SawyerPushAndReachEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"start": [0, 0.6, 0.1, 0.6]}, "start"),
        ({"state": [0, 0.6, 0.1]}, "4 finite"),
        ({"state": [0, 0.6, np.nan, 0.6]}, "4 finite"),
        ({"state": [0.5, 0.6, 0.1, 0.6]}, "0.5"),
        ({"goal": [0, 0.6, 0.1, 0.9]}, "0.9"),
        ({"state": [0, 0.6, 0.01, 0.6]}, "into the hand"),
        ({"goal": "far"}, "goal"),
    ],
)
def test_bad_reset_options_raise(options: dict, match: str) -> None:
    env = SawyerPushAndReachEnv()
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)


@pytest.mark.parametrize(
    "kwargs",
    [{"task": "eval"}, {"reward_type": "shaped"}, {"render_mode": "human"}],
)
def test_bad_constructor_arguments_raise(kwargs: dict) -> None:
    with pytest.raises(ValueError, match=str(next(iter(kwargs.values())))):
        SawyerPushAndReachEnv(**kwargs)


def test_bad_image_size_raises() -> None:
    with pytest.raises(ValueError, match="4"):
        SawyerPushAndReachImageEnv(image_size=4)


@pytest.mark.slow  # 9-65 s on the shared 2-core machine, mostly torch
def test_sb3_sac_her_relabels_channel_first_images() -> None:
    """SB3's HER on the image env: VecTransposeImage stores channel-first images, which
    reach ``compute_reward`` when goals are relabelled."""
    env = gym.make("ptp/SawyerPushAndReach-Image-v0")
    shapes = []
    compute_reward = env.unwrapped.compute_reward

    def recording(achieved: np.ndarray, desired: np.ndarray, info: object) -> np.ndarray:
        shapes.append(np.shape(achieved))
        return compute_reward(achieved, desired, info)

    env.unwrapped.compute_reward = recording
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        learning_starts=110,
        buffer_size=500,
        batch_size=8,
        policy_kwargs=dict(net_arch=[16]),
        seed=0,
        device="cpu",
    )
    model.learn(130)
    assert shapes and all(shape[-3:] == (3, 48, 48) for shape in shapes), shapes[:3]
    env.close()


def test_render_view_shows_goals() -> None:
    env = SawyerPushAndReachEnv(render_mode="rgb_array")
    env.reset(seed=0)
    view = env.render()
    assert view.shape == (480, 480, 3) and view.dtype == np.uint8
    assert SawyerPushAndReachEnv().render() is None
