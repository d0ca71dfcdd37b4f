"""TDM through SB3's own tools, the checks SB3's suite runs on its algorithms: vectorized
envs, predict, save and load (with and without the replay buffer), callbacks, evaluation,
policy_kwargs, learning-rate schedules, and a goal env of another kind."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CheckpointCallback,
    EvalCallback,
    StopTrainingOnRewardThreshold,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv
from torch import nn

import gym_ptp  # noqa: F401  (registers the ids)
from sb3_ptp import PlanningWrapper
from sb3_ptp.planning import GraphPlanner, SubgoalSpace
from sb3_ptp.tdm import TDM

ENV_ID = "ptp/PointmassUWall-v0"
MAX_TAU = 5


def make_model(env: Any = None, **kwargs: Any) -> TDM:
    settings: dict[str, Any] = dict(
        max_tau=MAX_TAU,
        policy_kwargs=dict(net_arch=[16, 16]),
        buffer_size=5000,
        learning_starts=100,
        seed=0,
    )
    settings.update(kwargs)
    return TDM("MultiInputPolicy", env if env is not None else gym.make(ENV_ID), **settings)


def fixed_observations(n: int = 4) -> dict[str, np.ndarray]:
    env = make_vec_env(ENV_ID, n_envs=n, seed=123)
    return env.reset()


def same_actions(a: TDM, b: TDM, obs: dict[str, np.ndarray]) -> bool:
    return bool(np.array_equal(a.predict(obs)[0], b.predict(obs)[0]))


# ----------------------------------------------------------------- vectorized envs
@pytest.mark.parametrize("vec_env_cls", [DummyVecEnv, SubprocVecEnv])
def test_trains_on_dummy_and_subprocess_vec_envs(vec_env_cls: type) -> None:
    # "module:id" makes the worker processes import gym_ptp, which registers the ids
    env = make_vec_env(f"gym_ptp:{ENV_ID}", n_envs=2, seed=0, vec_env_cls=vec_env_cls)
    model = make_model(env, learning_starts=0)  # updates wait for complete episodes
    model.learn(300)
    assert model.num_timesteps == 300 and model.replay_buffer.pos == 150
    assert model._n_updates > 0  # both envs' first episodes (100 steps) completed
    env.close()


# ------------------------------------------------------------------------ predict
@pytest.mark.parametrize("deterministic", [True, False])
def test_predict_single_and_batched_observations(deterministic: bool) -> None:
    model = make_model()
    batch = fixed_observations(3)
    actions, state = model.predict(batch, deterministic=deterministic)
    assert actions.shape == (3, 2) and state is None
    assert model.action_space.contains(actions[0])
    single = {key: value[1] for key, value in batch.items()}
    single_action, _ = model.predict(single, deterministic=deterministic)
    assert single_action.shape == (2,)
    np.testing.assert_allclose(single_action, actions[1], rtol=1e-6)
    # TD3's policy is deterministic: the flag changes nothing (noise is for training)
    np.testing.assert_array_equal(model.predict(batch, deterministic=not deterministic)[0], actions)


# ---------------------------------------------------------------------- save/load
@pytest.mark.parametrize("with_buffer", [False, True])
def test_save_load_continues_the_same_run(tmp_path: Path, with_buffer: bool) -> None:
    model = make_model()
    model.learn(300)
    model.save(tmp_path / "model")
    if with_buffer:
        model.save_replay_buffer(tmp_path / "buffer")
    loaded = TDM.load(tmp_path / "model", env=gym.make(ENV_ID))
    obs = fixed_observations()
    assert same_actions(model, loaded, obs)
    assert loaded.num_timesteps == 300 and loaded.max_tau == MAX_TAU
    if with_buffer:
        loaded.load_replay_buffer(tmp_path / "buffer")
        assert loaded.replay_buffer.pos == 300
        np.testing.assert_array_equal(loaded.replay_buffer.actions, model.replay_buffer.actions)
    else:
        assert loaded.replay_buffer.pos == 0
    updates = loaded._n_updates
    loaded.learn(200, reset_num_timesteps=False)
    assert loaded.num_timesteps == 500
    assert loaded.replay_buffer.pos == (500 if with_buffer else 200)
    # with the buffer, updates go on at once; without, they wait for the first complete
    # episode, which ends at the 100th step (time limit), and then go on at every step
    assert loaded._n_updates - updates == (200 if with_buffer else 101)


# ---------------------------------------------------------------------- callbacks
def test_eval_callback_and_stop_on_reward_threshold(tmp_path: Path) -> None:
    stop = StopTrainingOnRewardThreshold(reward_threshold=-1e9)  # met at the first eval
    eval_env = make_vec_env(ENV_ID, n_envs=1, seed=5)
    callback = EvalCallback(
        eval_env,
        callback_on_new_best=stop,
        eval_freq=150,
        n_eval_episodes=2,
        log_path=str(tmp_path),
        best_model_save_path=str(tmp_path),
    )
    model = make_model()
    model.learn(600, callback=callback)
    assert model.num_timesteps == 150  # stopped at the first evaluation
    logged = np.load(tmp_path / "evaluations.npz")
    assert logged["timesteps"].tolist() == [150]
    assert logged["results"].shape == (1, 2) and np.isfinite(logged["results"]).all()
    best = TDM.load(tmp_path / "best_model")
    assert same_actions(model, best, fixed_observations())


def test_checkpoint_callback_with_buffer_resumes(tmp_path: Path) -> None:
    callback = CheckpointCallback(
        save_freq=150, save_path=str(tmp_path), name_prefix="tdm", save_replay_buffer=True
    )
    model = make_model()
    model.learn(300, callback=callback)
    assert (tmp_path / "tdm_300_steps.zip").exists()
    assert (tmp_path / "tdm_replay_buffer_300_steps.pkl").exists()
    resumed = TDM.load(tmp_path / "tdm_300_steps", env=gym.make(ENV_ID))
    resumed.load_replay_buffer(tmp_path / "tdm_replay_buffer_300_steps.pkl")
    # SB3 calls the callback before it stores the step's transition: the checkpoint of
    # step 300 holds 299 (as for every SB3 off-policy algorithm)
    assert resumed.num_timesteps == 300 and resumed.replay_buffer.pos == 299
    stored = resumed.replay_buffer.actions[:299]
    np.testing.assert_array_equal(stored, model.replay_buffer.actions[:299])
    resumed.learn(100, reset_num_timesteps=False)
    assert resumed.num_timesteps == 400 and resumed.replay_buffer.pos == 399


def test_evaluate_policy_on_a_bare_tdm() -> None:
    model = make_model()
    env = make_vec_env(ENV_ID, n_envs=2, seed=1)
    rewards, lengths = evaluate_policy(model, env, n_eval_episodes=4, return_episode_rewards=True)
    assert len(rewards) == 4 and lengths == [100] * 4
    assert all(np.isfinite(rewards)) and max(rewards) < 0  # dense reward: minus distances


# ------------------------------------------------------------------ policy_kwargs
class SmallExtractor(BaseFeaturesExtractor):
    """A learnt extractor on TDM's Dict input (observation, desired_goal, tau)."""

    def __init__(self, observation_space: spaces.Dict, features_dim: int = 8) -> None:
        super().__init__(observation_space, features_dim)
        in_dim = sum(space.shape[0] for space in observation_space.spaces.values())
        self.net = nn.Sequential(nn.Linear(in_dim, features_dim), nn.ReLU())

    def forward(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        return self.net(th.cat([obs[key] for key in sorted(obs)], dim=1))


POLICY_KWARGS = {
    "net_arch_dict": (dict(net_arch=dict(pi=[16], qf=[32, 16])), True),
    "n_critics": (dict(n_critics=3), True),
    "rmsprop": (dict(optimizer_class=th.optim.RMSprop), True),
    "adam_kwargs": (dict(optimizer_kwargs=dict(eps=1e-5, weight_decay=1e-4)), True),
    "tanh": (dict(activation_fn=nn.Tanh), False),
    "combined_extractor": (dict(features_extractor_class=CombinedExtractor), False),
    "learnt_extractor": (
        dict(
            features_extractor_class=SmallExtractor, features_extractor_kwargs={"features_dim": 6}
        ),
        False,
    ),
}


@pytest.mark.parametrize("name", list(POLICY_KWARGS))
def test_td3_policy_kwargs(tmp_path: Path, name: str) -> None:
    """Each works, trains every parameter, uses explicit gradients only where exact, and
    round-trips through save and load."""
    kwargs, explicit = POLICY_KWARGS[name]
    model = make_model(policy_kwargs=dict(kwargs))
    policy = model.policy
    assert policy.explicit_gradients is explicit
    before = {key: value.clone() for key, value in policy.state_dict().items()}
    model.learn(300)
    changed = {
        key for key, value in policy.state_dict().items() if not th.equal(value, before[key])
    }
    assert changed == set(before), sorted(set(before) - changed)  # targets follow too
    if "n_critics" in kwargs:
        assert policy.critic.q_nets.n_nets == 3
    if "optimizer_class" in kwargs:
        assert isinstance(policy.critic.optimizer, th.optim.RMSprop)
    if "optimizer_kwargs" in kwargs:
        assert policy.actor.optimizer.param_groups[0]["eps"] == 1e-5
    if "activation_fn" in kwargs:
        assert isinstance(policy.actor.activation, nn.Tanh)
    model.save(tmp_path / "model")
    loaded = TDM.load(tmp_path / "model")
    assert loaded.policy.explicit_gradients is explicit
    assert same_actions(model, loaded, fixed_observations())


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(net_arch=dict(pi=[16])), "'pi' and 'qf'"),
        (dict(net_arch=[16, 0]), "positive integers"),
        (dict(activation_fn=th.relu), "nn.Module class"),
        (dict(features_extractor_class=nn.Linear), "BaseFeaturesExtractor"),
        (dict(n_critics=0), "n_critics"),
        (dict(n_critics=float("nan")), "n_critics"),
        (dict(share_features_extractor=True), "own features extractor"),
        (dict(optimizer_class="adam"), "torch.optim.Optimizer class"),
        (dict(optimizer_class=nn.Linear), "torch.optim.Optimizer class"),
    ],
)
def test_policy_kwargs_tdm_cannot_honour_are_refused(kwargs: dict, message: str) -> None:
    with pytest.raises((ValueError, TypeError), match=message):
        make_model(policy_kwargs=kwargs)


def test_explicit_gradients_cannot_be_forced_where_inexact() -> None:
    model = make_model(policy_kwargs=dict(activation_fn=nn.Tanh))
    with pytest.raises(ValueError, match="exact only for ReLU"):
        model.policy.explicit_gradients = True


# ------------------------------------------------------------ learning-rate schedules
def test_sb3_learning_rate_schedule_is_applied() -> None:
    model = make_model(learning_rate=lambda progress: 1e-3 * progress)
    model.learn(300)
    expected = 1e-3 * model._current_progress_remaining
    for optimizer in (model.actor.optimizer, model.critic.optimizer):
        assert optimizer.param_groups[0]["lr"] == pytest.approx(expected)
    assert expected < 1e-3 / 100


class StepScheduler(BaseCallback):
    """Steps a torch LR scheduler after every rollout."""

    def __init__(self, scheduler: th.optim.lr_scheduler.LRScheduler) -> None:
        super().__init__()
        self.scheduler = scheduler
        self.steps = 0

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        if self.model._n_updates > 0:  # the optimizer has stepped
            self.scheduler.step()
            self.steps += 1


def test_torch_lr_scheduler_drives_its_optimizer_without_warning() -> None:
    model = make_model()
    scheduler = th.optim.lr_scheduler.ExponentialLR(model.critic.optimizer, gamma=0.99)
    callback = StepScheduler(scheduler)
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*lr_scheduler.*")
        model.learn(300, callback=callback)
    assert callback.steps > 100
    assert model.critic.optimizer.param_groups[0]["lr"] == pytest.approx(
        1e-3 * 0.99**callback.steps
    )
    assert model.actor.optimizer.param_groups[0]["lr"] == pytest.approx(1e-3)  # SB3's


# ----------------------------------------------------- a goal env of another kind
class DriftingPointEnv(gym.Env):
    """A point with momentum: the observation holds position and velocity, the goal is a
    position, and the goal space is unbounded (as in Gymnasium-Robotics' mazes)."""

    def __init__(self) -> None:
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-np.inf, np.inf, (4,), np.float32),
                "achieved_goal": spaces.Box(-np.inf, np.inf, (2,), np.float32),
                "desired_goal": spaces.Box(-np.inf, np.inf, (2,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.state = np.zeros(4)
        self.goal = np.zeros(2)
        self.steps = 0

    def compute_reward(self, achieved: np.ndarray, desired: np.ndarray, info: Any) -> np.ndarray:
        return -np.linalg.norm(achieved - desired, axis=-1)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        self.state = np.concatenate([self.np_random.uniform(-1, 1, 2), np.zeros(2)])
        self.goal = self.np_random.uniform(-1, 1, 2)
        self.steps = 0
        return self._obs(), {"is_success": False}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        velocity = 0.5 * self.state[2:] + 0.1 * np.clip(action, -1, 1)
        self.state = np.concatenate([self.state[:2] + velocity, velocity])
        self.steps += 1
        distance = float(np.linalg.norm(self.state[:2] - self.goal))
        obs = self._obs()
        reward = float(self.compute_reward(obs["achieved_goal"], self.goal, None))
        return obs, reward, False, self.steps >= 40, {"is_success": distance < 0.15}

    def _obs(self) -> dict[str, np.ndarray]:
        position = self.state[:2].astype(np.float32)
        return {
            "observation": self.state.astype(np.float32),
            "achieved_goal": position,
            "desired_goal": self.goal.astype(np.float32),
        }


def at_rest(subgoals: np.ndarray) -> np.ndarray:
    """The observation of the point resting at each sub-goal."""
    return np.concatenate([subgoals, np.zeros_like(subgoals)], axis=-1)


def test_tdm_trains_and_plans_on_a_goal_env_with_velocities_and_unbounded_goals() -> None:
    env = DummyVecEnv([DriftingPointEnv])
    model = TDM(
        "MultiInputPolicy",
        env,
        max_tau=10,
        policy_kwargs=dict(net_arch=[64, 64]),
        learning_starts=400,
        seed=0,
    )
    eval_env = DummyVecEnv([DriftingPointEnv])
    eval_env.seed(7)
    before, _ = evaluate_policy(model, eval_env, n_eval_episodes=10)
    model.learn(4000)
    eval_env.seed(7)
    after, _ = evaluate_policy(model, eval_env, n_eval_episodes=10)
    assert after > before + 3.0, (before, after)  # summed distances over 40 steps shrink
    with pytest.raises(ValueError, match=r"SubgoalSpace\(to_observation=\.\.\.\)"):
        PlanningWrapper(model)
    planner = PlanningWrapper(model, space=SubgoalSpace(to_observation=at_rest), seed=0)
    # the unbounded goal space takes its bounds from the replay buffer's goals
    seen = model.replay_buffer.observations["achieved_goal"][: model.replay_buffer.pos, 0]
    np.testing.assert_allclose(planner.space.low, seen.min(axis=0))
    np.testing.assert_allclose(planner.space.high, seen.max(axis=0))
    eval_env.seed(7)
    planned, _ = evaluate_policy(planner, eval_env, n_eval_episodes=4)
    # planned, the same policy ends much nearer its goals (measured: -3.7 against -23.0
    # alone and -38.1 untrained, summed distances over 40 steps)
    assert planned > after + 5.0, (after, planned)
    plans = [plan for episode in planner.episode_plans for plan in episode]
    assert plans and all(
        (plan.subgoals >= planner.space.low - 1e-6).all()
        and (plan.subgoals <= planner.space.high + 1e-6).all()
        for plan in plans
    )
    graph = PlanningWrapper(
        model, planner="graph", space=SubgoalSpace(to_observation=at_rest), seed=0
    )
    assert isinstance(graph.planner, GraphPlanner) and graph.planner.graph is not None


def test_planner_on_unbounded_goals_without_bounds_or_seen_states_is_refused() -> None:
    model = TDM("MultiInputPolicy", DummyVecEnv([DriftingPointEnv]), max_tau=5, seed=0)
    with pytest.raises(ValueError, match="unbounded"):
        PlanningWrapper(model, space=SubgoalSpace(to_observation=at_rest, keep_near_seen=False))
    planner = PlanningWrapper(
        model,
        space=SubgoalSpace(low=-1.0, high=1.0, to_observation=at_rest, keep_near_seen=False),
    )
    assert planner.space.low.tolist() == [-1.0, -1.0]
