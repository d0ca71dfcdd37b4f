"""The latent goal wrappers: env checkers, the rewards by hand (also for goals that
TDM's buffer and SB3's HerReplayBuffer relabel, with one env and several), no true state
in the policy's inputs, one encoding per image, and bad input."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.her import HerReplayBuffer

import gym_ptp  # noqa: F401  (registers the ids)
from gym_ptp import geometry
from gym_ptp.envs.pointmass import PointmassUWallImageEnv
from sb3_ptp.planning import (
    HerValue,
    PaperCEM,
    PriorStart,
    SeenStart,
    StepCEM,
    SubgoalDensity,
    SubgoalSpace,
)
from sb3_ptp.tdm import TDM
from sb3_ptp.vae import ConvVAE, VAEConfig, latent_planner_kwargs
from sb3_ptp.vae.wrapper import (
    LatentGoalWrapper,
    LatentStates,
    VecLatentGoalWrapper,
    load_buffer_states,
    save_buffer_states,
)

POINTMASS = "ptp/PointmassUWall-Image-v0"
IMAGE_IDS = [POINTMASS, "ptp/SawyerPushAndReach-Image-v0"]
LATENT = 6
ALL_GOALS = dict(rollout=0.2, env=0.2, buffer=0.2, future=0.4)  # "env": the wrapper's goal pool


@pytest.fixture(scope="module")
def vae() -> ConvVAE:
    th.manual_seed(0)
    return ConvVAE(VAEConfig(latent_dim=LATENT)).eval()


@pytest.fixture(scope="module")
def density() -> SubgoalDensity:
    """A flow over points of the latents' size (what it was fit on does not matter to the
    reward's arithmetic, which the tests check)."""
    points = np.random.default_rng(0).normal(size=(400, LATENT))
    fitted = SubgoalDensity(floor_quantile=0.0)
    fitted.fit(points, max_steps=20, seed=0)
    return fitted


class StateRecorder(BaseCallback):
    """Remembers, independently of the wrapper, the true state behind every latent goal
    the rollouts produced (from the info dicts of the image env)."""

    def __init__(self) -> None:
        super().__init__()
        self.states: dict[bytes, np.ndarray] = {}

    def remember(self, latents: np.ndarray, states: list[np.ndarray]) -> None:
        for latent, state in zip(np.asarray(latents, np.float32), states, strict=True):
            self.states.setdefault(latent.tobytes(), np.asarray(state))

    def _on_step(self) -> bool:
        obs = self.locals["new_obs"]
        for index, info in enumerate(self.locals["infos"]):
            # at an episode's end the info describes the final step, whose observation
            # is the terminal one (new_obs already belongs to the next episode)
            final = info.get("terminal_observation")
            seen = final if final is not None else {key: obs[key][index] for key in obs}
            self.remember(seen["achieved_goal"][None], [info["state_achieved_goal"]])
            self.remember(seen["desired_goal"][None], [info["state_desired_goal"]])
        return True

    def lookup(self, latents: np.ndarray) -> np.ndarray:
        return np.stack([self.states[row.tobytes()] for row in np.asarray(latents, np.float32)])


class GoalPoolRecorder:
    """Remembers the goal images the image env draws for the wrapper's goal pool, with
    the positions it drew them from (goals no rollout showed, so no info dict names
    their states), by patching the env class in this process."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.images: list[np.ndarray] = []
        self.positions: list[np.ndarray] = []
        draw_positions = PointmassUWallImageEnv.sample_goal_positions
        draw_images = PointmassUWallImageEnv.sample_goals

        drawing: list[np.ndarray] = []  # the positions drawn inside one sample_goals

        def sample_goal_positions(env: PointmassUWallImageEnv, n: int) -> np.ndarray:
            positions = draw_positions(env, n)
            drawing.append(np.array(positions))
            return positions

        def sample_goals(env: PointmassUWallImageEnv, n: int) -> np.ndarray:
            drawing.clear()
            images = draw_images(env, n)
            (positions,) = drawing  # one draw of positions per call (not a reset's)
            self.images.append(np.array(images))
            self.positions.append(positions)
            return images

        monkeypatch.setattr(PointmassUWallImageEnv, "sample_goal_positions", sample_goal_positions)
        monkeypatch.setattr(PointmassUWallImageEnv, "sample_goals", sample_goals)

    def teach(self, recorder: StateRecorder, vae: ConvVAE) -> None:
        """Tell ``recorder`` the position behind the latent of every pool goal."""
        for images, positions in zip(self.images, self.positions, strict=True):
            recorder.remember(vae.embed(images), list(positions))


def relabelling_sac(env: Any, buffer_size: int) -> SAC:
    """A tiny SAC with SB3's HerReplayBuffer that only collects (random actions)."""
    return SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        learning_starts=10_000,
        buffer_size=buffer_size,
        policy_kwargs=dict(net_arch=[8]),
        seed=0,
    )


def wrapped_envs(vae: ConvVAE, n_envs: int = 1, **wrapper_kwargs: Any) -> Any:
    """A seeded DummyVecEnv of image pointmasses, each in its own LatentGoalWrapper
    (``wrapper_kwargs``: its other arguments)."""
    return make_vec_env(
        POINTMASS,
        n_envs=n_envs,
        seed=0,
        wrapper_class=LatentGoalWrapper,
        wrapper_kwargs=dict(vae=vae, **wrapper_kwargs),
    )


def pointmass_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a.astype(np.float64) - b.astype(np.float64), axis=-1)


def assert_true_state_rewards(rewards: np.ndarray, expected: np.ndarray) -> None:
    """Equal to the rewards of the true states, except where the renderer drew two states
    identically (one latent, the state first seen: off by less than a pixel, 0.17)."""
    close = np.isclose(rewards, expected, rtol=1e-5, atol=1e-6)
    assert close.mean() > 0.9, close.mean()
    np.testing.assert_allclose(rewards, expected, atol=0.17)


@pytest.mark.parametrize("env_id", IMAGE_IDS)
@pytest.mark.parametrize("reward", ["state", "latent"])
def test_wrapper_passes_the_env_checkers(vae: ConvVAE, env_id: str, reward: str) -> None:
    env = LatentGoalWrapper(gym.make(env_id), vae, reward=reward)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=False)
    obs, _ = env.reset(seed=0)
    assert obs["observation"].shape == (LATENT,) and obs["observation"].dtype == np.float32
    np.testing.assert_array_equal(obs["observation"], obs["achieved_goal"])
    env.close()


@pytest.mark.parametrize("reward", ["state", "latent"])
def test_step_rewards_equal_hand_computed_distances(vae: ConvVAE, reward: str) -> None:
    env = LatentGoalWrapper(gym.make(POINTMASS), vae, reward=reward)
    obs, _ = env.reset(seed=1)
    # full steps (1.5 pixels): states that render identically (documented in LatentStates,
    # moves under a third of a pixel) would share a latent and its first state
    angles = np.random.default_rng(0).uniform(0, 2 * np.pi, size=5)
    for angle in angles:
        action = np.array([np.cos(angle), np.sin(angle)], dtype=np.float32)
        obs, step_reward, _, _, info = env.step(action)
        if reward == "state":
            expected = -pointmass_distance(info["state_achieved_goal"], info["state_desired_goal"])
        else:
            expected = -np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])
        assert step_reward == pytest.approx(float(expected), rel=1e-6)
        relabelled = env.compute_reward(obs["achieved_goal"][None], obs["desired_goal"][None], [{}])
        assert relabelled[0] == pytest.approx(step_reward, rel=1e-6)


def test_relabelling_goals_come_from_a_pool_encoded_once(
    vae: ConvVAE, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[int] = []
    embed = vae.embed
    monkeypatch.setattr(vae, "embed", lambda images: calls.append(len(images)) or embed(images))
    env = LatentGoalWrapper(gym.make(POINTMASS), vae, goal_pool_size=20)
    env.reset(seed=0)
    calls.clear()
    goals = np.concatenate([env.sample_goals(50), env.sample_goals(50)])
    assert calls == [20]  # rendered and encoded once, on the first draw
    assert goals.shape == (100, LATENT) and goals.dtype == np.float32
    assert len({goal.tobytes() for goal in goals}) <= 20
    states = env.goals.states.lookup(goals)  # each with the true state behind it
    assert geometry.is_valid_state(states).all()
    for bad in (0, float("nan"), "10"):
        with pytest.raises(ValueError, match="goal_pool_size"):
            LatentGoalWrapper(gym.make(POINTMASS), vae, goal_pool_size=bad)


def test_one_encoding_per_image(vae: ConvVAE, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    embed = vae.embed
    monkeypatch.setattr(vae, "embed", lambda images: calls.append(len(images)) or embed(images))
    env = LatentGoalWrapper(gym.make(POINTMASS), vae)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    assert calls == [2, 1]  # observation and goal at reset; the new observation per step
    calls.clear()
    venv = VecLatentGoalWrapper(make_vec_env(POINTMASS, n_envs=3, seed=0), vae)
    venv.reset()
    venv.step(np.zeros((3, 2), np.float32))
    assert calls == [6, 3]  # all envs' images in one batch
    # at an episode's end: new observations, new goals and terminal observations, one batch
    raw = make_vec_env(POINTMASS, n_envs=3, seed=0)
    raw.reset()
    raw.step(np.zeros((3, 2), np.float32))
    dones = np.zeros(3, dtype=bool)
    while not dones.any():
        calls.clear()
        action = np.random.default_rng(len(calls)).uniform(-1, 1, (3, 2)).astype(np.float32)
        _, _, dones, infos = venv.step(action)
        _, _, raw_dones, raw_infos = raw.step(action)
    assert (dones == raw_dones).all()
    assert calls == [3 + 2 * int(dones.sum())]
    for index in np.flatnonzero(dones):
        terminal = infos[index]["terminal_observation"]
        expected = embed(raw_infos[index]["terminal_observation"]["observation"][None])[0]
        np.testing.assert_allclose(terminal["observation"], expected, atol=1e-5)  # batch size
        np.testing.assert_array_equal(terminal["achieved_goal"], terminal["observation"])


def test_stamped_state_does_not_reach_the_latents(vae: ConvVAE) -> None:
    """The same image with another state stamped into it gives the same latent."""
    env = LatentGoalWrapper(gym.make(POINTMASS), vae)
    env.reset(seed=2)
    image = env.unwrapped.scene.observation(np.array([1.0, 3.0], np.float32))
    from gym_ptp.envs.state_stamp import stamp_state

    other = stamp_state(image.copy(), np.array([-3.0, -3.0], np.float32))
    assert not np.array_equal(image, other)
    np.testing.assert_array_equal(env.goals.encode(image[None]), env.goals.encode(other[None]))


def tdm_samples(env: Any, vectorized: bool, recorder: StateRecorder) -> tuple[Any, np.ndarray]:
    """600 transitions of TDM's buffer (every relabelling strategy) after 240 steps, and
    whether each one's goal came from the env's goal pool (it is no latent the buffer
    stores, as a goal or as an achieved state)."""
    model = TDM(
        "MultiInputPolicy",
        env,
        max_tau=3,
        vectorized=vectorized,
        relabel_ratios=ALL_GOALS,
        learning_starts=10_000,
        policy_kwargs=dict(net_arch=[8]),
        seed=0,
    )
    model.learn(240, callback=recorder)
    data = model.replay_buffer.sample(600)
    buffer = model.replay_buffer
    stored = {
        row.tobytes()
        for key, part in (
            ("desired_goal", buffer.observations),
            ("achieved_goal", buffer.next_observations),
        )
        for row in part[key][: buffer.pos].reshape(-1, part[key].shape[-1])
    }
    goals = data.observations["desired_goal"].numpy()
    return data, np.array([goal.tobytes() not in stored for goal in goals])


@pytest.mark.parametrize("n_envs, vec_wrapper", [(1, False), (2, False), (2, True)])
@pytest.mark.parametrize("vectorized", [False, True])
def test_true_state_rewards_exact_for_goals_relabelled_by_tdm(
    vae: ConvVAE,
    n_envs: int,
    vec_wrapper: bool,
    vectorized: bool,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    pool = 50  # goals of TDM's "env" relabelling, encoded once
    if vec_wrapper:
        venv = make_vec_env(POINTMASS, n_envs=n_envs, seed=0)
        env = VecLatentGoalWrapper(venv, vae, goal_pool_size=pool)
    else:
        states = LatentStates()  # shared by the envs of one process
        env = wrapped_envs(vae, n_envs, states=states, goal_pool_size=pool)
    recorder, pool_goals = StateRecorder(), GoalPoolRecorder(monkeypatch)
    data, from_pool = tdm_samples(env, vectorized, recorder)
    pool_goals.teach(recorder, vae)
    tau = data.observations["tau"].numpy()[:, 0]
    achieved = recorder.lookup(data.next_observations["achieved_goal"].numpy())
    desired = recorder.lookup(data.observations["desired_goal"].numpy())
    if vectorized:
        expected = -np.abs(achieved - desired) * (tau == 0)[:, None]
    else:
        expected = (-pointmass_distance(achieved, desired) * (tau == 0))[:, None]
    assert (tau == 0).sum() > 50
    assert data.rewards.shape[1] == (2 if vectorized else 1)  # the state's dims
    assert_true_state_rewards(data.rewards.numpy(), expected)
    assert 0.1 < from_pool.mean() < 0.3  # the env strategy's 20%: goals of the pool
    assert_true_state_rewards(data.rewards.numpy()[from_pool], expected[from_pool])


@pytest.mark.parametrize("vec_wrapper", [False, True])
@pytest.mark.parametrize("vectorized", [False, True])
def test_latent_rewards_are_latent_distances_for_goals_relabelled_by_tdm(
    vae: ConvVAE, vec_wrapper: bool, vectorized: bool
) -> None:
    if vec_wrapper:
        env = VecLatentGoalWrapper(make_vec_env(POINTMASS, n_envs=2, seed=0), vae, reward="latent")
    else:
        env = wrapped_envs(vae, reward="latent")
    data, from_pool = tdm_samples(env, vectorized, StateRecorder())
    assert from_pool.any()
    tau = data.observations["tau"].numpy()[:, 0]
    offset = (
        data.next_observations["achieved_goal"].numpy() - data.observations["desired_goal"].numpy()
    )
    if vectorized:  # per latent dimension (Eq. 4 split as Eq. 2 splits the state's)
        expected = -np.abs(offset) * (tau == 0)[:, None]
    else:
        expected = (-np.linalg.norm(offset, axis=1) * (tau == 0))[:, None]
    assert (tau == 0).sum() > 50 and data.rewards.shape[1] == expected.shape[1]
    np.testing.assert_allclose(data.rewards.numpy(), expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("n_envs, vec_wrapper", [(1, False), (2, False), (2, True)])
def test_true_state_rewards_exact_for_goals_relabelled_by_her(
    vae: ConvVAE, n_envs: int, vec_wrapper: bool
) -> None:
    if vec_wrapper:
        env = VecLatentGoalWrapper(make_vec_env(POINTMASS, n_envs=n_envs, seed=0), vae)
    else:
        env = wrapped_envs(vae, n_envs, states=LatentStates())
    recorder = StateRecorder()
    model = relabelling_sac(env, buffer_size=2000)
    model.learn(240, callback=recorder)
    data = model.replay_buffer.sample(400)
    achieved = recorder.lookup(data.next_observations["achieved_goal"].numpy())
    desired = recorder.lookup(data.observations["desired_goal"].numpy())
    expected = -pointmass_distance(achieved, desired)
    assert_true_state_rewards(data.rewards.numpy()[:, 0], expected)
    assert (data.observations["desired_goal"] == data.next_observations["desired_goal"]).all()
    buffer = model.replay_buffer
    episode_goals = {row.tobytes() for row in buffer.observations["desired_goal"][: buffer.pos]}
    relabelled = [
        goal.tobytes() not in episode_goals for goal in data.observations["desired_goal"].numpy()
    ]
    assert np.mean(relabelled) > 0.6  # HER's future goals (4 of 5 by default) were scored too


def test_sparse_true_state_rewards_for_goals_relabelled_by_her(vae: ConvVAE) -> None:
    """The benchmarks' sparse reward (0 within SUCCESS_DISTANCE of the goal, else -1) on
    HER's relabelled goals: equal to the env's reward of the true states, both values
    present, and any difference only where two states the renderer drew alike straddle
    the threshold (within a pixel, 0.17, of it)."""
    from gym_ptp.envs.pointmass import SUCCESS_DISTANCE

    venv = make_vec_env(POINTMASS, n_envs=2, seed=0, env_kwargs=dict(reward_type="sparse"))
    recorder = StateRecorder()
    model = relabelling_sac(VecLatentGoalWrapper(venv, vae), buffer_size=2000)
    model.learn(240, callback=recorder)
    data = model.replay_buffer.sample(400)
    achieved = recorder.lookup(data.next_observations["achieved_goal"].numpy())
    desired = recorder.lookup(data.observations["desired_goal"].numpy())
    distance = pointmass_distance(achieved, desired)
    expected = -(distance >= SUCCESS_DISTANCE).astype(np.float64)
    rewards = data.rewards.numpy()[:, 0]
    assert set(np.unique(rewards)) == {-1.0, 0.0}
    differ = rewards != expected
    assert differ.mean() <= 0.02
    assert (np.abs(distance[differ] - SUCCESS_DISTANCE) < 0.17).all()


def test_a_resumed_run_keeps_the_true_state_rewards_of_its_saved_buffer(
    vae: ConvVAE, tmp_path: Any
) -> None:
    """A new wrapper (a resumed run) knows no latent of the saved buffer: the states saved
    beside the buffer give its relabelled goals the same true-state rewards as before."""

    def wrapped() -> VecLatentGoalWrapper:
        return VecLatentGoalWrapper(make_vec_env(POINTMASS, n_envs=1, seed=0), vae)

    recorder = StateRecorder()
    model = relabelling_sac(wrapped(), buffer_size=1000)
    model.learn(220, callback=recorder)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    assert save_buffer_states(model.get_env(), model.replay_buffer, tmp_path / "states.npz")

    resumed = relabelling_sac(wrapped(), buffer_size=1000)
    resumed.load_replay_buffer(tmp_path / "buffer.pkl")
    with pytest.raises(KeyError, match="no image of this wrapper produced"):
        resumed.replay_buffer.sample(200)
    with pytest.raises(FileNotFoundError, match="true states"):
        load_buffer_states(resumed.get_env(), tmp_path / "missing.npz")
    assert load_buffer_states(resumed.get_env(), tmp_path / "states.npz")
    data = resumed.replay_buffer.sample(400)
    achieved = recorder.lookup(data.next_observations["achieved_goal"].numpy())
    desired = recorder.lookup(data.observations["desired_goal"].numpy())
    assert_true_state_rewards(data.rewards.numpy()[:, 0], -pointmass_distance(achieved, desired))

    latent_env = VecLatentGoalWrapper(make_vec_env(POINTMASS, n_envs=1), vae, reward="latent")
    assert not save_buffer_states(latent_env, model.replay_buffer, tmp_path / "unused.npz")
    assert not (tmp_path / "unused.npz").exists()  # latent rewards need no states


@pytest.mark.parametrize("n_envs, vec_wrapper", [(1, False), (2, False), (2, True)])
def test_latent_rewards_are_latent_distances_under_her(
    vae: ConvVAE, n_envs: int, vec_wrapper: bool
) -> None:
    """Eq. 4 on HER's relabelled goals, with one env and several; the replay buffer holds
    float32 latents, never images."""
    if vec_wrapper:
        env = VecLatentGoalWrapper(make_vec_env(POINTMASS, n_envs=n_envs, seed=0), vae, "latent")
    else:
        env = wrapped_envs(vae, n_envs, reward="latent")
    model = relabelling_sac(env, buffer_size=1000)
    model.learn(220)
    for key, stored in model.replay_buffer.observations.items():
        assert stored.dtype == np.float32 and stored.shape[-1] == LATENT, key
    data = model.replay_buffer.sample(200)
    a = data.next_observations["achieved_goal"].numpy()
    d = data.observations["desired_goal"].numpy()
    np.testing.assert_allclose(
        data.rewards.numpy()[:, 0], -np.linalg.norm(a - d, axis=1), rtol=1e-5
    )


@pytest.mark.parametrize("reward", ["state", "latent"])
def test_sac_her_trains_on_the_wrapper(vae: ConvVAE, reward: str) -> None:
    """SB3's SAC with its HerReplayBuffer trains on latents: gradient steps run, the
    networks change and stay finite."""
    env = VecLatentGoalWrapper(make_vec_env(POINTMASS, n_envs=2, seed=0), vae, reward=reward)
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        learning_starts=200,
        batch_size=64,
        policy_kwargs=dict(net_arch=[16]),
        seed=0,
    )
    before = [param.detach().clone() for param in model.policy.parameters()]
    model.learn(400)
    assert model._n_updates == 100  # one per step of the 2 envs after learning_starts
    after = list(model.policy.parameters())
    assert all(th.isfinite(param).all() for param in after)
    assert all(not th.equal(old, new) for old, new in zip(before, after, strict=True))
    assert "train/critic_loss" in model.logger.name_to_value
    assert np.isfinite(model.logger.name_to_value["train/critic_loss"])


@pytest.mark.parametrize("reward", ["state", "latent"])
def test_tdm_trains_on_the_vec_wrapper(vae: ConvVAE, reward: str) -> None:
    """TDM (vectorized rewards of either kind) trains on the VecEnv wrapper the
    benchmarks use: gradient steps run once the first episodes end, the networks change
    and stay finite."""
    env = VecLatentGoalWrapper(make_vec_env(POINTMASS, n_envs=2, seed=0), vae, reward=reward)
    model = TDM(
        "MultiInputPolicy",
        env,
        max_tau=5,
        learning_starts=200,  # the first episodes (100 steps each) end at 200 env steps
        batch_size=32,
        policy_kwargs=dict(net_arch=[16]),
        seed=0,
    )
    before = [param.detach().clone() for param in model.policy.parameters()]
    model.learn(300)
    assert model._n_updates == 100  # one per env step (of either env) after learning_starts
    after = list(model.policy.parameters())
    assert all(th.isfinite(param).all() for param in after)
    assert all(not th.equal(old, new) for old, new in zip(before, after, strict=True))
    assert np.isfinite(model.logger.name_to_value["train/critic_loss"])


@pytest.mark.parametrize("reward_type", ["sparse", "dense"])
def test_her_value_detects_the_true_state_reward_on_latents(vae: ConvVAE, reward_type) -> None:
    """The HER value adapter asks the env's reward about goals from the replay buffer: a
    true-state reward knows only latents of images it encoded (before any, it cannot
    tell)."""
    env = VecLatentGoalWrapper(
        make_vec_env(POINTMASS, n_envs=1, seed=0, env_kwargs=dict(reward_type=reward_type)), vae
    )
    model = relabelling_sac(env, buffer_size=1000)
    assert HerValue(model).reward == "unknown"
    model.learn(120)
    assert HerValue(model).reward == reward_type


@pytest.mark.parametrize("vec_wrapper", [False, True])
def test_flow_rewards_are_base_space_distances(
    vae: ConvVAE, density: SubgoalDensity, vec_wrapper: bool
) -> None:
    """A step's reward and a relabelled goal's, one by one and per dimension for TDM, are
    minus the distance between the two latents' base points of the flow."""
    if vec_wrapper:
        env = VecLatentGoalWrapper(
            make_vec_env(POINTMASS, n_envs=2, seed=0), vae, reward="flow", density=density
        )
    else:
        env = wrapped_envs(vae, reward="flow", density=density)
    obs = env.reset()
    obs, rewards, _, _ = env.step(np.ones((env.num_envs, 2), np.float32))
    apart = density.to_base(obs["achieved_goal"]) - density.to_base(obs["desired_goal"])
    np.testing.assert_allclose(rewards, -np.linalg.norm(apart, axis=1), rtol=1e-5)
    data, from_pool = tdm_samples(env, True, StateRecorder())
    assert from_pool.any()
    tau = data.observations["tau"].numpy()[:, 0]
    apart = density.to_base(data.next_observations["achieved_goal"].numpy()) - density.to_base(
        data.observations["desired_goal"].numpy()
    )
    assert data.rewards.shape[1] == LATENT and (tau == 0).sum() > 50
    expected = -np.abs(apart) * (tau == 0)[:, None]
    # the flow runs in float32, on batches of other sizes than here
    np.testing.assert_allclose(data.rewards.numpy(), expected, rtol=1e-4, atol=1e-5)


def test_a_flow_reward_needs_a_fitted_density_of_the_latents(
    vae: ConvVAE, density: SubgoalDensity
) -> None:
    with pytest.raises(ValueError, match="needs a SubgoalDensity fitted"):
        LatentGoalWrapper(gym.make(POINTMASS), vae, reward="flow")
    with pytest.raises(ValueError, match="needs a SubgoalDensity fitted"):
        LatentGoalWrapper(gym.make(POINTMASS), vae, reward="flow", density=SubgoalDensity())
    other = SubgoalDensity()
    other.fit(np.random.default_rng(0).normal(size=(50, LATENT + 1)), max_steps=2)
    with pytest.raises(ValueError, match="latents have 6"):
        LatentGoalWrapper(gym.make(POINTMASS), vae, reward="flow", density=other)
    with pytest.raises(ValueError, match="takes none"):
        VecLatentGoalWrapper(make_vec_env(POINTMASS, n_envs=1), vae, density=density)
    env = LatentGoalWrapper(gym.make(POINTMASS), vae, reward="latent")
    with pytest.raises(ValueError, match="true-state or the flow reward"):
        env.vector_reward(np.zeros((1, LATENT)), np.zeros((1, LATENT)))


def test_bad_input_is_refused(vae: ConvVAE, tmp_path: Any) -> None:
    with pytest.raises(ValueError, match="image goal env"):
        LatentGoalWrapper(gym.make("ptp/PointmassUWall-v0"), vae)
    with pytest.raises(ValueError, match="the VAE takes"):
        LatentGoalWrapper(gym.make(POINTMASS), ConvVAE(image_size=32))
    with pytest.raises(ValueError, match="reward must be"):
        LatentGoalWrapper(gym.make(POINTMASS), vae, reward="pixels")
    env = LatentGoalWrapper(gym.make(POINTMASS), vae)
    env.reset(seed=0)
    with pytest.raises(KeyError, match="no image of this wrapper produced"):
        env.compute_reward(
            np.zeros((1, LATENT), np.float32), np.ones((1, LATENT), np.float32), [{}]
        )
    model = TDM(
        "MultiInputPolicy", DummyVecEnv([lambda: env]), max_tau=3, policy_kwargs=dict(net_arch=[8])
    )
    model.save(tmp_path / "tdm")
    other = LatentGoalWrapper(gym.make(POINTMASS), ConvVAE(VAEConfig(latent_dim=LATENT + 2)))
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        TDM.load(tmp_path / "tdm", env=DummyVecEnv([lambda: other]))


@pytest.mark.parametrize("start", [PriorStart, SeenStart])
def test_planning_in_latent_space_projects_every_candidate(
    vae: ConvVAE, start: type[PriorStart]
) -> None:
    """PTP's planner: CEM starts from the VAE's latent prior (or from the replay buffer's
    latents), every candidate is projected before it is scored, so the chosen sub-goals
    are projections too; they decode to images, and evaluate_policy runs the planner on
    the latent env."""
    from stable_baselines3.common.evaluation import evaluate_policy

    from sb3_ptp import PlanningWrapper

    env = wrapped_envs(vae)
    model = TDM(
        "MultiInputPolicy",
        env,
        max_tau=5,
        learning_starts=150,
        policy_kwargs=dict(net_arch=[16]),
        seed=0,
    )
    model.learn(250)
    inputs: list[np.ndarray] = []
    outputs: list[np.ndarray] = []

    def project(latents: np.ndarray) -> np.ndarray:
        inputs.append(latents.copy())
        outputs.append(vae.project(latents))
        return outputs[-1]

    planner = PlanningWrapper(
        model,
        # Eq. 3's fixed segments: always n_segments - 1 sub-goals
        planner=PaperCEM(
            n_segments=3,
            segment_steps=5,
            start=start(mean=vae.prior_mean, std=vae.prior_std),
            cem_kwargs=dict(population_size=32, n_iterations=2),
        ),
        space=SubgoalSpace(project=project),
        seed=0,
    )
    assert planner.space.low is None  # a Gaussian start, not the buffer's bounding box
    obs = env.reset()
    planner.predict(obs)
    plan = planner.episode_plans[0][-1]
    assert len(plan.subgoals) == 2  # n_segments - 1
    assert outputs  # candidates went through the projection
    # CEM's first population (the straight line's sub-goals are projected before it)
    population = [batch for batch in inputs if len(batch) == 32 * len(plan.subgoals)]
    assert population
    if start is SeenStart:  # the first population: latents of the replay buffer
        buffer = model.replay_buffer.observations["achieved_goal"][: model.replay_buffer.pos]
        first = population[0].astype(np.float32)
        assert (first[:, None] == buffer.reshape(1, -1, LATENT)).all(-1).any(1).all()
    projected = np.concatenate(outputs)
    for subgoal in plan.subgoals:
        assert np.isclose(projected, subgoal, atol=1e-6).all(axis=1).any()
    assert vae.decode_images(plan.subgoals).shape == (len(plan.subgoals), 48, 48, 3)
    mean, _ = evaluate_policy(planner, env, n_eval_episodes=1)
    assert np.isfinite(mean)


def test_cem_starts_from_the_given_prior_and_refuses_a_vae_of_another_size(
    vae: ConvVAE,
) -> None:
    """CEM's first Gaussian population is drawn from the start's ``mean`` / ``std`` (here
    the VAE's prior, shifted so that it cannot pass for CEM's default N(0, 1)); a prior of
    another latent size is refused when the planner is built."""
    from sb3_ptp import PlanningWrapper

    env = wrapped_envs(vae)
    model = TDM("MultiInputPolicy", env, max_tau=5, policy_kwargs=dict(net_arch=[8]), seed=0)
    batches: list[np.ndarray] = []

    def project(latents: np.ndarray) -> np.ndarray:
        batches.append(latents.copy())
        return latents

    mean = np.asarray(vae.prior_mean) + 5.0
    std = np.asarray(vae.prior_std) * 0.1
    planner = PlanningWrapper(
        model,
        planner=PaperCEM(
            n_segments=2,
            segment_steps=5,
            start=PriorStart(mean=mean, std=std),
            cem_kwargs=dict(population_size=400, n_iterations=1),
        ),
        space=SubgoalSpace(project=project),
        seed=0,
    )
    planner.predict(env.reset())
    # the first batch of 400: CEM's first population (the straight line's one sub-goal,
    # projected before it, is no draw)
    draws = next(batch for batch in batches if len(batch) == 400)
    assert draws.shape == (400, LATENT)
    np.testing.assert_allclose(draws.mean(axis=0), mean, atol=0.5 * std.max())
    np.testing.assert_allclose(draws.std(axis=0), std, rtol=0.25)

    other = ConvVAE(VAEConfig(latent_dim=LATENT + 2))
    with pytest.raises(ValueError, match="latent size does not match"):
        PlanningWrapper(
            model,
            planner=StepCEM(start=PriorStart(mean=other.prior_mean)),
            space=SubgoalSpace(project=other.project),
        )
    with pytest.raises(ValueError, match="latent size does not match"):
        PlanningWrapper(model, **latent_planner_kwargs(other))


def test_latent_planner_kwargs_build_ptp_and_its_ablation(vae: ConvVAE) -> None:
    """The helper's parts: PTP (Eq. 3) projects with the VAE and starts from its prior;
    the ablation neither projects nor keeps sub-goals near seen latents."""
    ptp = latent_planner_kwargs(vae, start=SeenStart)
    assert isinstance(ptp["planner"], PaperCEM)
    assert ptp["space"].project == vae.project and ptp["space"].keep_near_seen is None
    assert type(ptp["planner"].start) is SeenStart
    np.testing.assert_array_equal(ptp["planner"].start.mean, vae.prior_mean)
    np.testing.assert_array_equal(ptp["planner"].start.std, vae.prior_std)
    ablation = latent_planner_kwargs(vae, projected=False)
    assert ablation["space"].keep_near_seen is False and ablation["space"].project is None
    assert type(ablation["planner"].start) is PriorStart
    np.testing.assert_array_equal(ablation["planner"].start.mean, vae.prior_mean)
    by_steps = latent_planner_kwargs(vae, {"name": "cem", "cem_kwargs": {"n_iterations": 2}})
    assert isinstance(by_steps["planner"], StepCEM)
    assert by_steps["planner"].cem_kwargs["n_iterations"] == 2
    # a flow of the seen latents in place of prior and projection (fit when it binds)
    flow = latent_planner_kwargs(vae, "cem", density="fit")
    assert flow["space"].project is None and isinstance(flow["space"].density, SubgoalDensity)
    assert not flow["space"].density.fitted
