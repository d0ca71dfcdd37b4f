"""TDM: relabelling, targets, save/load, bad input and a short pointmass training run."""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.her import HerReplayBuffer

import gym_ptp  # noqa: F401  (registers the ids)
from sb3_ptp.common.baselines import make_td3_her
from sb3_ptp.common.evaluation import evaluate_goal_policy, horizon_for_step
from sb3_ptp.common.goal_env import tdm_reward
from sb3_ptp.tdm import RELABEL_STRATEGIES, TDM
from sb3_ptp.tdm.buffers import NO_ENV_FACTS, TDMReplayBufferSamples
from sb3_ptp.tdm.policies import BatchedMLP

ENV_ID = "ptp/PointmassUWall-v0"
SMALL = dict(net_arch=[32, 32])
MAX_TAU = 5


class TinyGoalEnv(gym.Env):
    """A 3-D goal env (other spaces than the pointmass), optionally broken on purpose."""

    def __init__(self, batched_reward: bool = True, has_reward: bool = True) -> None:
        box = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Dict(
            {"observation": box, "achieved_goal": box, "desired_goal": box}
        )
        self.action_space = box
        self.batched_reward = batched_reward
        if not has_reward:
            self.compute_reward = None  # type: ignore[assignment]

    def compute_reward(self, achieved: np.ndarray, desired: np.ndarray, info: Any) -> np.ndarray:
        if not self.batched_reward:
            return -float(np.linalg.norm(achieved - desired))  # scalar only
        return -np.linalg.norm(achieved - desired, axis=-1)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        return self._obs(), 0.0, False, False, {}

    def _obs(self) -> dict[str, np.ndarray]:
        point = self.np_random.uniform(-1, 1, 3).astype(np.float32)
        return {"observation": point, "achieved_goal": point, "desired_goal": point}


def make_model(**kwargs: Any) -> TDM:
    settings: dict[str, Any] = dict(
        max_tau=MAX_TAU, policy_kwargs=dict(SMALL), buffer_size=5000, learning_starts=100, seed=0
    )
    settings.update(kwargs)
    return TDM("MultiInputPolicy", gym.make(ENV_ID), **settings)


@pytest.fixture(scope="module")
def filled() -> TDM:
    """A TDM whose buffer holds 8 random-action episodes of the pointmass (no training)."""
    model = make_model(learning_starts=10_000, vectorized=False)
    model.learn(800)
    return model


def test_bad_input_is_refused_at_construction() -> None:
    with pytest.raises(ValueError, match="Dict observation"):
        TDM("MultiInputPolicy", "Pendulum-v1")
    with pytest.raises(ValueError, match="compute_reward"):
        TDM("MultiInputPolicy", TinyGoalEnv(has_reward=False))
    with pytest.raises(ValueError, match="batch"):
        TDM("MultiInputPolicy", TinyGoalEnv(batched_reward=False))
    for bad in (0, 2.5, float("nan"), float("inf"), "25", True):
        with pytest.raises(ValueError, match="max_tau"):
            make_model(max_tau=bad)
    with pytest.raises(ValueError, match="sum to 1"):
        make_model(relabel_ratios={"rollout": 0.5, "future": 0.4})
    with pytest.raises(ValueError, match="Unknown"):
        make_model(relabel_ratios={"her": 1.0})
    for threads in (0, 1.5, float("nan"), "2"):
        with pytest.raises(ValueError, match="n_threads"):
            make_model(n_threads=threads)


@pytest.mark.parametrize(
    "key, space, message",
    [
        (
            "observation",
            spaces.Box(-1.0, 1.0, (3, 2), np.float32),
            r"observation\['observation'\] must be a 1-D Box",
        ),
        ("desired_goal", spaces.Discrete(3), r"observation\['desired_goal'\] must be a 1-D Box"),
        ("achieved_goal", spaces.Box(-1.0, 1.0, (2,), np.float32), "the same shape"),
        ("achieved_goal", None, r"lacks the keys \['achieved_goal'\]"),
    ],
)
def test_goal_env_spaces_tdm_cannot_use_are_refused(
    key: str, space: spaces.Space | None, message: str
) -> None:
    env = TinyGoalEnv()
    entries = {**env.observation_space.spaces, key: space}
    env.observation_space = spaces.Dict({k: v for k, v in entries.items() if v is not None})
    with pytest.raises(ValueError, match=message):
        TDM("MultiInputPolicy", env)


def test_tdm_reward_matches_equation_2() -> None:
    achieved = np.array([[0.0, 0.0], [1.0, 2.0]], np.float32)
    desired = np.array([[1.0, -1.0], [0.0, 0.0]], np.float32)
    rewards, terminals = tdm_reward(achieved, desired, np.array([0, 3]))
    np.testing.assert_allclose(rewards, [[-1.0, -1.0], [0.0, 0.0]])
    np.testing.assert_array_equal(terminals, [[1.0], [0.0]])
    rewards, _ = tdm_reward(
        achieved,
        desired,
        np.array([0, 0]),
        vectorized=False,
        compute_reward=lambda a, d, i: -np.linalg.norm(a - d, axis=-1),
    )
    np.testing.assert_allclose(rewards[:, 0], [-np.sqrt(2), -np.sqrt(5)], rtol=1e-6)


def test_relabelled_rewards_and_terminals_agree_with_tau(filled: TDM) -> None:
    buffer = filled.replay_buffer
    env = filled.get_env()
    for vectorized in (False, True):
        buffer.vectorized = vectorized
        data = buffer.sample(4000)
        tau = data.observations["tau"].numpy()[:, 0]
        assert set(np.unique(tau)) == set(range(MAX_TAU + 1))
        np.testing.assert_array_equal(
            data.next_observations["tau"].numpy()[:, 0], np.maximum(tau - 1, 0)
        )
        np.testing.assert_array_equal(data.dones.numpy()[:, 0], tau == 0)
        achieved = data.next_observations["achieved_goal"].numpy()
        goal = data.observations["desired_goal"].numpy()
        np.testing.assert_array_equal(goal, data.next_observations["desired_goal"].numpy())
        rewards = data.rewards.numpy()
        if vectorized:
            expected = -np.abs(achieved - goal) * (tau == 0)[:, None]
        else:
            env_reward = env.env_method("compute_reward", achieved, goal, None, indices=[0])[0]
            expected = (env_reward * (tau == 0))[:, None]
        np.testing.assert_allclose(rewards, expected, rtol=1e-5, atol=1e-6)
    buffer.vectorized = False


def test_one_draw_split_into_minibatches(filled: TDM) -> None:
    """``train`` draws all of its minibatches at once and splits them: consecutive,
    complete slices of every field."""
    data = filled.replay_buffer.sample(3 * 50)
    parts = data.split(50)
    assert len(parts) == 3
    for index, part in enumerate(parts):
        rows = slice(50 * index, 50 * (index + 1))
        assert th.equal(part.actions, data.actions[rows])
        assert th.equal(part.rewards, data.rewards[rows])
        assert th.equal(part.dones, data.dones[rows])
        for key, value in data.observations.items():
            assert th.equal(part.observations[key], value[rows])
            assert th.equal(part.next_observations[key], data.next_observations[key][rows])


def test_each_strategy_takes_its_goals_from_where_it_says(filled: TDM) -> None:
    buffer = filled.replay_buffer
    size = buffer.pos
    achieved = buffer.next_observations["achieved_goal"][:size, 0]
    rows = np.random.randint(0, size, 20_000)
    envs = np.zeros_like(rows)
    goals, strategy = buffer.relabel_goals(rows, envs)
    fractions = np.bincount(strategy, minlength=4) / len(rows)
    expected = np.array([0.2, 0.2, 0.2, 0.4])
    assert np.all(np.abs(fractions - expected) < 4 * np.sqrt(expected * (1 - expected) / len(rows)))

    def hits(goal: np.ndarray) -> np.ndarray:
        return np.flatnonzero((achieved == goal).all(axis=1))

    code = {name: i for i, name in enumerate(RELABEL_STRATEGIES)}
    rollout = strategy == code["rollout"]
    np.testing.assert_array_equal(
        goals[rollout], buffer.observations["desired_goal"][rows[rollout], 0]
    )
    for row, goal in zip(
        rows[strategy == code["future"]][:500], goals[strategy == code["future"]], strict=False
    ):
        where = hits(goal)
        start = buffer.ep_start[row, 0]
        assert ((row <= where) & (where < start + buffer.ep_length[row, 0])).any(), (
            "future goal outside [t, episode end)"
        )
    assert all(len(hits(goal)) > 0 for goal in goals[strategy == code["buffer"]][:500])
    env_goals = goals[strategy == code["env"]]
    assert all(len(hits(goal)) == 0 for goal in env_goals[:500])  # fresh, not from the buffer
    assert np.all(np.abs(env_goals) <= 3.5)


def test_env_strategy_falls_back_to_stored_goals(
    filled: TDM, monkeypatch: pytest.MonkeyPatch
) -> None:
    buffer = filled.replay_buffer
    monkeypatch.setattr(buffer.env, "has_attr", lambda name: False)
    buffer._facts_env = None  # asked once per env: ask this one again
    stored = buffer.observations["desired_goal"][: buffer.pos, 0]
    for goal in buffer._env_goals(50):
        assert (stored == goal).all(axis=1).any()


def test_env_goals_come_in_chunks_each_used_once(
    filled: TDM, monkeypatch: pytest.MonkeyPatch
) -> None:
    buffer = filled.replay_buffer
    calls: list[int] = []
    counter = iter(range(10**6))

    def numbered_goals(method: str, n: int, indices: list[int]) -> list[np.ndarray]:
        calls.append(n)  # goal i is (i, -i): every goal says where it came in the stream
        return [np.array([[i, -i] for i in (next(counter) for _ in range(n))], np.float32)]

    monkeypatch.setattr(buffer.env, "env_method", numbered_goals)
    buffer._facts_env = None  # forget the goals drawn before the patch
    sizes = [26, 700, 500, 3000, 1]
    drawn = np.concatenate([buffer._env_goals(n) for n in sizes])
    np.testing.assert_array_equal(drawn[:, 0], np.arange(sum(sizes)))  # in order, none twice
    assert calls == [1024, 1024, 2178, 1024]  # a chunk at a time, larger when one asks more

    state = buffer.__getstate__()
    assert state["_goal_chunk"] is None and state["_facts_env"] is None
    old_state = {k: v for k, v in state.items() if k not in NO_ENV_FACTS}
    buffer.__setstate__(old_state)  # a buffer pickled before the chunks were kept
    buffer.set_env(filled.env)
    monkeypatch.undo()
    assert np.all(np.abs(buffer._env_goals(5)) <= 3.5)  # fresh goals from the new env


def test_batched_mlp_equals_separate_networks() -> None:
    net = BatchedMLP(2, 5, 3, [8, 6])
    x = th.randn(4, 5)
    out = net(x)
    for k in range(2):
        h = x
        for i, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
            h = h @ w[k] + b[k, 0]
            h = th.relu(h) if i < 2 else h
        th.testing.assert_close(out[k], h)
        th.testing.assert_close(net.forward_one(x, k), h)


def test_critic_target_on_a_hand_made_batch_equals_the_formula() -> None:
    model = make_model(target_policy_noise=0.0, learning_rate=0.0, learning_starts=10_000)
    model.learn(100)  # one complete random episode: train() draws from complete episodes
    model.set_logger(configure(None, []))
    n = 6
    obs = {
        "observation": th.randn(n, 2),
        "achieved_goal": th.randn(n, 2),
        "desired_goal": th.randn(n, 2),
        "tau": th.tensor([[0.0], [1.0], [2.0], [0.0], [5.0], [3.0]]),
    }
    next_obs = {**obs, "observation": th.randn(n, 2), "tau": (obs["tau"] - 1).clamp(min=0)}
    dones = (obs["tau"] == 0).float()
    rewards = th.randn(n, 2) * dones
    batch = TDMReplayBufferSamples(obs, th.rand(n, 2) * 2 - 1, next_obs, dones, rewards)
    model.replay_buffer.sample = lambda *args, **kwargs: batch  # type: ignore[method-assign]
    policy = model.policy

    def mlp(net: BatchedMLP, k: int, x: th.Tensor) -> th.Tensor:
        return net.forward_one(x, k)

    with th.no_grad():
        feats = th.cat(
            [next_obs["observation"], next_obs["desired_goal"], next_obs["tau"] / MAX_TAU], 1
        )
        next_action = policy.actor_target.from_features(feats)
        q_in = th.cat([feats, next_action], 1)
        q_next = th.minimum(
            mlp(policy.critic_target.q_nets, 0, q_in), mlp(policy.critic_target.q_nets, 1, q_in)
        )
        target = rewards + (1 - dones) * 1.0 * q_next
        cur_feats = th.cat([obs["observation"], obs["desired_goal"], obs["tau"] / MAX_TAU], 1)
        cur_in = th.cat([cur_feats, batch.actions], 1)
        expected = sum(
            ((mlp(policy.critic.q_nets, k, cur_in) - target) ** 2).mean() for k in range(2)
        )
    model.train(gradient_steps=1, batch_size=n)
    assert model.logger.name_to_value["train/critic_loss"] == pytest.approx(
        float(expected), rel=1e-5
    )


def test_predict_and_value_take_tau(filled: TDM) -> None:
    obs = filled.get_env().reset()
    default, _ = filled.predict(obs, deterministic=True)  # default_tau: max_tau
    np.testing.assert_array_equal(default, filled.predict(obs, tau=MAX_TAU, deterministic=True)[0])
    batched, _ = filled.predict(obs, tau=3, deterministic=True)
    single, _ = filled.predict({k: v[0] for k, v in obs.items()}, tau=3, deterministic=True)
    with_key, _ = filled.predict({**obs, "tau": np.array([[3.0]])}, deterministic=True)
    np.testing.assert_allclose(batched[0], single, rtol=1e-6)
    np.testing.assert_allclose(batched, with_key, rtol=1e-6)
    values = filled.value(th.zeros(7, 2), th.ones(7, 2), th.arange(7).clamp(max=5))
    assert values.shape == (7,) and not values.requires_grad
    assert filled.value(th.zeros(7, 2), th.ones(7, 2), 2, reduction="none").shape == (7, 1)


def test_save_load_round_trip_and_learn_continues(tmp_path: Any) -> None:
    model = make_model()
    threads = th.get_num_threads()
    model.learn(300)
    assert th.get_num_threads() == threads  # torch's setting is left as it was
    model.save(tmp_path / "tdm")
    model.save_replay_buffer(tmp_path / "buffer")
    env = DummyVecEnv([lambda: gym.make(ENV_ID)])
    loaded = TDM.load(tmp_path / "tdm", env=env)
    loaded.load_replay_buffer(tmp_path / "buffer")
    obs = env.reset()
    obs = {k: np.repeat(v, 4, axis=0) for k, v in obs.items()}
    tau = np.arange(4)
    np.testing.assert_array_equal(
        model.predict(obs, tau=tau, deterministic=True)[0],
        loaded.predict(obs, tau=tau, deterministic=True)[0],
    )
    s, g = th.randn(9, 2), th.randn(9, 2)
    th.testing.assert_close(model.value(s, g, 4), loaded.value(s, g, 4), rtol=0, atol=0)
    assert loaded.max_tau == MAX_TAU and loaded.replay_buffer.max_tau == MAX_TAU
    loaded.learn(200, reset_num_timesteps=False)
    assert loaded.num_timesteps == 500
    with pytest.raises(ValueError, match="spaces do not match"):
        TDM.load(tmp_path / "tdm", env=TinyGoalEnv())


def test_the_saved_replay_buffer_holds_no_env(tmp_path: Any) -> None:
    """An env that cannot be pickled (a latent wrapper holds a VAE and renderers) does not
    stop the buffer from being saved, and the buffer file holds no copy of the env."""
    import pickle

    from stable_baselines3.common.save_util import load_from_pkl

    model = make_model()
    model.learn(300)

    class Unpicklable:
        def __reduce__(self):
            raise pickle.PicklingError("this env cannot be pickled")

    model.get_env().unpicklable = Unpicklable()
    model.save_replay_buffer(tmp_path / "buffer")
    saved = load_from_pkl(tmp_path / "buffer")
    assert saved.env is None and saved._facts_env is None
    assert saved.pos == model.replay_buffer.pos


def test_bare_tdm_works_with_sb3_evaluation_and_its_default_tau() -> None:
    from stable_baselines3.common.evaluation import evaluate_policy

    model = make_model(default_tau=2)
    env = make_vec_env(ENV_ID, n_envs=2, seed=0)
    rewards, lengths = evaluate_policy(model, env, n_eval_episodes=2, return_episode_rewards=True)
    assert lengths == [100, 100]
    obs = env.reset()
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], model.predict(obs, tau=2, deterministic=True)[0]
    )
    for bad in (-1, MAX_TAU + 1, 1.5, float("nan"), "2"):
        with pytest.raises(ValueError, match="default_tau"):
            make_model(default_tau=bad)


def test_many_envs_wait_for_complete_episodes() -> None:
    """16 envs of 100-step episodes with learning_starts=1000: no episode has ended when
    updates would begin, and learning waits for one instead of failing."""
    env = make_vec_env(ENV_ID, n_envs=16, seed=0)
    model = TDM("MultiInputPolicy", env, max_tau=MAX_TAU, policy_kwargs=dict(SMALL), seed=0)
    model.learn(1_920)
    assert model.num_timesteps == 1_920
    assert model._n_updates > 0  # updates started once the first episodes ended


def test_load_without_env_is_for_inference(tmp_path: Any) -> None:
    model = make_model()
    model.learn(150)
    model.save(tmp_path / "tdm")
    loaded = TDM.load(tmp_path / "tdm")
    assert loaded.get_env() is None
    obs = model.get_env().reset()
    np.testing.assert_array_equal(
        model.predict(obs, tau=3, deterministic=True)[0],
        loaded.predict(obs, tau=3, deterministic=True)[0],
    )
    s, g = th.randn(5, 2), th.randn(5, 2)
    th.testing.assert_close(model.value(s, g, 3), loaded.value(s, g, 3), rtol=0, atol=0)
    with pytest.raises(ValueError, match="needs an env to learn"):
        loaded.learn(10)
    loaded.set_env(make_vec_env(ENV_ID, n_envs=1, seed=1))
    loaded.learn(150)  # the buffer got the env: relabelling and learning run
    assert loaded.replay_buffer.env is loaded.get_env()


@pytest.mark.parametrize("flushing", [False, True])
@pytest.mark.parametrize("n_threads", [None, 1, 3])
def test_learn_restores_torch_settings(flushing: bool, n_threads: int | None) -> None:
    from sb3_ptp.tdm.tdm import _flushes_denormals

    threads = th.get_num_threads()
    th.set_flush_denormal(flushing)
    model = make_model(n_threads=n_threads)
    seen: list[tuple[int, bool]] = []
    model.train = lambda *args, **kwargs: seen.append(  # type: ignore[method-assign]
        (th.get_num_threads(), _flushes_denormals())
    )
    try:
        model.learn(120)
        # during learn: the threads asked for, denormals flushed (flush_denormal=True)
        assert seen and set(seen) == {(threads if n_threads is None else n_threads, True)}
        assert _flushes_denormals() == flushing
        assert th.get_num_threads() == threads
    finally:
        th.set_flush_denormal(False)


def test_rollout_tau_counts_down_and_restarts() -> None:
    model = make_model(learning_starts=10_000)
    seen: list[int] = []
    original = model._store_transition

    def spy(*args: Any) -> None:
        seen.append(int(model._rollout_tau[0]))
        original(*args)

    model._store_transition = spy  # type: ignore[method-assign]
    model.learn(203)
    expected = [MAX_TAU - (t % 100) % (MAX_TAU + 1) for t in range(203)]
    assert seen == expected


def test_horizon_modes() -> None:
    steps = np.arange(100)
    np.testing.assert_array_equal(horizon_for_step("remaining", steps, 100, None, 99), 99 - steps)
    np.testing.assert_array_equal(horizon_for_step("remaining", steps, 100, None, 25)[:75], 25)
    fixed = horizon_for_step("fixed", steps, 100, 25, 25)
    np.testing.assert_array_equal(fixed[:28], [*range(25, -1, -1), 25, 24])


NEARBY = [  # (start, goal) pairs 2-2.5 apart with a free straight path
    ((-3.0, 3.0), (-0.5, 3.0)),
    ((0.5, 3.0), (2.5, 2.5)),
    ((3.2, 0.0), (3.2, 2.2)),
    ((-3.2, -1.0), (-3.2, 1.2)),
    ((0.0, -2.8), (0.0, -0.6)),
    ((-2.5, -3.3), (0.0, -3.3)),
    ((3.2, -3.2), (1.0, -3.3)),
    ((-0.6, -0.5), (0.6, -2.5)),
]


def nearby_success(model: TDM, horizon: int = 30) -> float:
    """Success rate of reaching the :data:`NEARBY` goals within ``horizon`` steps."""
    env = gym.make(ENV_ID, max_episode_steps=horizon)
    successes = []
    for start, goal in NEARBY:
        obs, _ = env.reset(seed=0, options={"state": np.array(start), "goal": np.array(goal)})
        for t in range(horizon):
            tau = horizon_for_step("fixed", np.array(t), horizon, model.max_tau, model.max_tau)
            action, _ = model.predict(obs, tau=tau, deterministic=True)
            obs, _, _, _, info = env.step(action)
        successes.append(info["is_success"])
    return float(np.mean(successes))


def test_short_training_reaches_nearby_goals() -> None:
    model = make_model(max_tau=10, policy_kwargs=dict(net_arch=[64, 64]), learning_starts=500)
    before = nearby_success(model)
    model.learn(3000)
    after = nearby_success(model)
    assert after >= before + 0.5, (before, after)


@pytest.mark.slow
def test_training_with_paper_networks_reaches_nearby_goals() -> None:
    model = make_model(max_tau=10, policy_kwargs=None, learning_starts=1000, buffer_size=20_000)
    before = nearby_success(model)
    model.learn(8000)
    after = nearby_success(model)
    assert after >= max(0.85, before + 0.5), (before, after)


def test_untrained_tdm_fails_the_test_task(filled: TDM) -> None:
    """The evaluation runs every episode of the test task to its end, and an untrained
    TDM stays far from the goal behind the wall."""
    env = DummyVecEnv([lambda: gym.make("ptp/PointmassUWall-Test-v0") for _ in range(2)])
    result = evaluate_goal_policy(filled, env, n_episodes=3, tau_mode="fixed", tau=MAX_TAU, seed=0)
    assert result["n_episodes"] == 3 and result["success_rate"] == 0.0
    assert result["final_distance"] > 1.0


def test_explicit_gradients_equal_autograd() -> None:
    policy = make_model().policy
    n = 16
    obs = {
        "observation": th.randn(n, 2),
        "desired_goal": th.randn(n, 2),
        "tau": th.randint(0, MAX_TAU + 1, (n, 1)).float(),
    }
    features = policy.features(obs)
    actions, target = th.rand(n, 2) * 2 - 1, th.randn(n, 2)
    critic_params = list(policy.critic.parameters())
    actor_params = list(policy.actor.parameters())
    loss = policy.critic_gradients(obs, actions, target)
    q_values = policy.critic.from_features(features, actions)
    expected_loss = sum(((q_values[k] - target) ** 2).mean() for k in range(2))
    assert loss == pytest.approx(expected_loss.item(), rel=1e-5)
    for param, grad in zip(
        critic_params, th.autograd.grad(expected_loss, critic_params), strict=True
    ):
        th.testing.assert_close(param.grad, grad, rtol=1e-4, atol=1e-6)
    critic_grads = [param.grad.clone() for param in critic_params]
    loss = policy.actor_gradients(obs)
    actor_loss = -policy.critic.q1_forward(obs, policy.actor(obs)).sum(dim=1).mean()
    assert loss == pytest.approx(actor_loss.item(), rel=1e-5)
    for param, grad in zip(actor_params, th.autograd.grad(actor_loss, actor_params), strict=True):
        th.testing.assert_close(param.grad, grad, rtol=1e-4, atol=1e-6)
    for param, grad in zip(critic_params, critic_grads, strict=True):
        th.testing.assert_close(param.grad, grad, rtol=0, atol=0)


@pytest.mark.parametrize("optimizer_class", [th.optim.Adam, th.optim.SGD])
def test_train_takes_the_same_steps_by_explicit_gradients_and_by_autograd(
    optimizer_class: type[th.optim.Optimizer],
) -> None:
    """TDM.train itself, from the same state on the same minibatches: the explicit path
    and the autograd path end at the same actor, critics and targets."""
    kwargs = dict(
        policy_kwargs=dict(SMALL, optimizer_class=optimizer_class),
        learning_starts=100,
        # no env goals: their chunk, drawn once and consumed in order, is shared state
        relabel_ratios={"rollout": 0.3, "buffer": 0.3, "future": 0.4},
    )
    explicit = make_model(**kwargs)
    explicit.learn(300)
    autograd = make_model(**kwargs)
    autograd.set_logger(configure(None, []))
    autograd.policy.load_state_dict(explicit.policy.state_dict())
    for name in ("actor", "critic"):  # a copy: loading would share the moment tensors
        state = copy.deepcopy(getattr(explicit, name).optimizer.state_dict())
        getattr(autograd, name).optimizer.load_state_dict(state)
    autograd.replay_buffer = explicit.replay_buffer
    autograd._n_updates = explicit._n_updates
    autograd.policy.explicit_gradients = False
    assert explicit.policy.explicit_gradients
    before = {name: param.clone() for name, param in explicit.policy.named_parameters()}
    for model in (explicit, autograd):
        np.random.seed(3)
        th.manual_seed(3)
        model.train(gradient_steps=4, batch_size=32)
    trained = dict(explicit.policy.named_parameters())
    for name, param in autograd.policy.named_parameters():
        th.testing.assert_close(param, trained[name], rtol=1e-5, atol=1e-6)
        assert not th.equal(param, before[name])  # every tensor moved: not a no-op compared


@pytest.mark.filterwarnings("ignore:rich is experimental")
def test_several_envs_progress_bar_and_tensorboard(tmp_path: Any) -> None:
    env = make_vec_env(ENV_ID, n_envs=3, seed=0)
    model = TDM(
        "MultiInputPolicy",
        env,
        max_tau=MAX_TAU,
        policy_kwargs=SMALL,
        buffer_size=1000,
        learning_starts=300,
        tensorboard_log=str(tmp_path),
        seed=0,
    )
    model.learn(450, progress_bar=True)
    assert model.num_timesteps == 450 and model._n_updates == 150
    assert model.replay_buffer.pos == 150 and model._rollout_tau.shape == (3,)
    assert any(tmp_path.iterdir())
    data = model.replay_buffer.sample(64)
    assert data.rewards.shape == (64, 2) and data.observations["tau"].shape == (64, 1)


def test_td3_her_baseline_runs_through_the_same_evaluation() -> None:
    baseline = make_td3_her(gym.make(ENV_ID), policy_kwargs=SMALL, buffer_size=1000, seed=0)
    assert isinstance(baseline.replay_buffer, HerReplayBuffer) and baseline.batch_size == 128
    assert baseline.action_noise is not None
    env = DummyVecEnv([lambda: gym.make("ptp/PointmassUWall-Test-v0")])
    result = evaluate_goal_policy(baseline, env, n_episodes=2, seed=0)
    assert result["n_episodes"] == 2


def test_predict_and_value_reject_bad_horizons() -> None:
    model = TDM(
        "MultiInputPolicy",
        gym.make("ptp/PointmassUWall-v0"),
        max_tau=5,
        learning_starts=100,
        policy_kwargs={"net_arch": [8]},
    )
    env = model.get_env()
    obs = env.reset()
    for bad in (-1, 6, float("nan"), 2.5):
        with pytest.raises(ValueError, match="tau must be whole numbers in"):
            model.predict(obs, tau=bad)
        with pytest.raises(ValueError, match="tau must be whole numbers in"):
            model.predict({**obs, "tau": np.full((1, 1), bad, np.float32)})
        with pytest.raises(ValueError, match="tau must be whole numbers in"):
            model.value(th.as_tensor(obs["observation"]), th.as_tensor(obs["desired_goal"]), bad)
    with pytest.raises(ValueError, match="not both"):
        model.predict({**obs, "tau": np.ones((1, 1), np.float32)}, tau=1)
    batch = {key: np.repeat(value, 5, axis=0) for key, value in obs.items()}
    with pytest.raises(ValueError, match="tau has 3 values for 5 observations"):
        model.predict(batch, tau=np.array([1, 2, 3]))
    model.predict(obs, tau=5)  # the bounds themselves are fine
    model.predict(batch, tau=np.arange(5))
    model.predict(obs, tau=np.float32(3.0))  # a whole number in a float is fine


class StepCountEnv(gym.Env):
    """Observations say (episode, step): which stored transition a sample came from.
    Episodes end after ``length`` steps, by termination or by time limit."""

    def __init__(self, length: int, terminate: bool) -> None:
        box = spaces.Box(-1e6, 1e6, (3,), np.float32)
        self.observation_space = spaces.Dict(
            {"observation": box, "achieved_goal": box, "desired_goal": box}
        )
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.length, self.terminate = length, terminate
        self.episode, self.t = -1, 0

    def compute_reward(self, achieved: np.ndarray, desired: np.ndarray, info: Any) -> np.ndarray:
        return -np.linalg.norm(achieved - desired, axis=-1)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        self.episode, self.t = self.episode + 1, 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        self.t += 1
        end = self.t == self.length
        return self._obs(), 0.0, end and self.terminate, end and not self.terminate, {}

    def _obs(self) -> dict[str, np.ndarray]:
        point = np.array([self.episode, self.t, 0.0], np.float32)
        return {"observation": point, "achieved_goal": point, "desired_goal": -point}


def count_model(length: int, terminate: bool, steps: int, buffer_size: int = 5000) -> TDM:
    env = DummyVecEnv([lambda: StepCountEnv(length, terminate)])
    model = TDM(
        "MultiInputPolicy",
        env,
        max_tau=MAX_TAU,
        policy_kwargs=dict(SMALL),
        buffer_size=buffer_size,
        learning_starts=10**6,  # random actions, no training: only the buffer matters
        seed=0,
    )
    model.learn(steps)
    return model


def test_real_termination_is_terminal_at_every_tau() -> None:
    """A true env termination ends the bootstrap whatever tau says; elsewhere only tau = 0
    does (the time limit of the other episodes is not terminal)."""
    model = count_model(length=7, terminate=True, steps=70)
    data = model.replay_buffer.sample(4000)
    tau = data.observations["tau"].numpy()[:, 0]
    last = data.next_observations["observation"].numpy()[:, 1] == 7
    dones = data.dones.numpy()[:, 0]
    assert last.sum() > 100 and (last & (tau > 0)).sum() > 100
    np.testing.assert_array_equal(dones[last], 1.0)
    np.testing.assert_array_equal(dones[~last], tau[~last] == 0)
    truncated = count_model(length=7, terminate=False, steps=70).replay_buffer.sample(4000)
    tau = truncated.observations["tau"].numpy()[:, 0]
    np.testing.assert_array_equal(truncated.dones.numpy()[:, 0], tau == 0)


def test_buffer_wrap_around_drops_overwritten_episodes() -> None:
    """25 slots, 10-step episodes, 37 steps: episode 0 is gone, episode 1 is partly
    overwritten (so dropped whole), episode 3 is unfinished: every sample, and every
    future goal, comes from episode 2, the one intact complete episode."""
    model = count_model(length=10, terminate=False, steps=37, buffer_size=25)
    buffer = model.replay_buffer
    buffer.relabel_ratios = {"future": 1.0}
    buffer._relabel_cdf = np.array([0.0, 0.0, 0.0, 1.0])
    data = buffer.sample(2000)
    episode, step = data.observations["observation"].numpy()[:, :2].T
    np.testing.assert_array_equal(episode, 2)
    goal = data.observations["desired_goal"].numpy()
    np.testing.assert_array_equal(goal[:, 0], 2)  # future goals of the same episode
    assert (goal[:, 1] > step).all() and set(np.unique(step)) == set(range(10))


def test_complete_episode_check_agrees_with_a_full_scan() -> None:
    """``has_complete_episode`` (a remembered witness, rescanned once overwritten) says
    what scanning every episode length says, at every step of a buffer that wraps many
    times with episodes of varied length on two envs, before the first episode ends too."""
    env = DummyVecEnv([lambda length=length: StepCountEnv(length, True) for length in (6, 9)])
    model = TDM(
        "MultiInputPolicy",
        env,
        max_tau=MAX_TAU,
        policy_kwargs=dict(SMALL),
        buffer_size=24,  # 12 rows per env: an episode of 9 and one of 6 fit, barely
        learning_starts=10**6,
        seed=0,
    )
    buffer = model.replay_buffer
    answers = []

    class Check(BaseCallback):
        def _on_step(self) -> bool:
            answers.append(buffer.has_complete_episode())
            assert answers[-1] == bool((buffer.ep_length > 0).any())
            return True

    model.learn(200, callback=Check())
    assert answers[:5] == [False] * 5 and all(answers[9:])
    assert buffer.full and buffer.has_complete_episode()


def test_sampling_before_any_complete_episode_is_a_clear_error() -> None:
    buffer = count_model(length=10, terminate=False, steps=5).replay_buffer
    assert not buffer.has_complete_episode()
    with pytest.raises(RuntimeError, match="before the end of the first episode"):
        buffer.sample(8)


def test_layer_params_stay_the_modules_own_parameters(tmp_path: Any) -> None:
    """The training loops read the (weight, bias) tuples; they must be the very
    parameters that load_state_dict, .to() and the optimizers see."""
    policy = make_model().policy
    other = make_model(seed=1).policy
    policy.load_state_dict(other.state_dict())
    policy.to(th.device("cpu"))
    for network in (policy.actor, policy.critic.q_nets, policy.actor_target):
        params = [param for pair in network.layer_params for param in pair]
        assert {id(p) for p in params} == {id(p) for p in network.parameters()}
        assert len(params) == len(list(network.parameters()))
    weight = policy.critic.q_nets.layer_params[0][0]
    th.testing.assert_close(weight, other.critic.q_nets.layer_params[0][0])
    assert any(weight is p for p in policy.critic.optimizer.param_groups[0]["params"])


def test_sampled_goals_do_not_share_memory(filled: TDM) -> None:
    data = filled.replay_buffer.sample(64)
    goal, next_goal = data.observations["desired_goal"], data.next_observations["desired_goal"]
    th.testing.assert_close(goal, next_goal)
    goal.add_(1.0)
    assert not th.equal(goal, next_goal)


def test_reward_scale_multiplies_the_relabelled_reward() -> None:
    model = make_model(learning_starts=10_000, reward_scale=10.0)
    model.learn(300)
    data = model.replay_buffer.sample(3000)
    tau = data.observations["tau"].numpy()[:, 0]
    achieved = data.next_observations["achieved_goal"].numpy()
    goal = data.observations["desired_goal"].numpy()
    expected = -10.0 * np.abs(achieved - goal) * (tau == 0)[:, None]
    np.testing.assert_allclose(data.rewards.numpy(), expected, rtol=1e-5, atol=1e-6)
    assert np.abs(data.rewards.numpy()).max() > 10.0


def test_actor_and_targets_update_every_policy_delay_steps(filled: TDM) -> None:
    """Update 1 moves the critics only; update 2 also moves the actor, and then every
    target parameter becomes ``(1 - tau) target + tau online`` (Polyak)."""
    model, policy = filled, filled.policy
    model._n_updates = 0

    def snapshot(module: th.nn.Module) -> list[th.Tensor]:
        return [p.detach().clone() for p in module.parameters()]

    actor, critic = snapshot(policy.actor), snapshot(policy.critic)
    actor_target, critic_target = snapshot(policy.actor_target), snapshot(policy.critic_target)
    model.train(gradient_steps=1, batch_size=32)
    assert all(th.equal(a, b) for a, b in zip(actor, snapshot(policy.actor), strict=True))
    assert not any(th.equal(a, b) for a, b in zip(critic, snapshot(policy.critic), strict=True))
    for before, module in (
        (actor_target, policy.actor_target),
        (critic_target, policy.critic_target),
    ):
        assert all(th.equal(a, b) for a, b in zip(before, snapshot(module), strict=True))
    model.train(gradient_steps=1, batch_size=32)
    assert not any(th.equal(a, b) for a, b in zip(actor, snapshot(policy.actor), strict=True))
    polyak = model.tau
    for before, online, target in (
        (actor_target, policy.actor, policy.actor_target),
        (critic_target, policy.critic, policy.critic_target),
    ):
        for old, new, now in zip(before, snapshot(online), snapshot(target), strict=True):
            th.testing.assert_close(now, (1 - polyak) * old + polyak * new, rtol=1e-6, atol=1e-7)
