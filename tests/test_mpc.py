"""Random-shooting MPC with a learned dynamics ensemble (the paper's model-based baseline)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

import gym_ptp  # noqa: F401  (registers the ids)
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.experiments.mpc_learner import MPCLearner
from sb3_ptp.mpc import DynamicsConfig, DynamicsEnsemble, RandomShootingMPC, collect_transitions


class OpenPointEnv(gym.Env):
    """A point in an open plane, moved ``STEP`` per unit of action; goals within reach."""

    STEP = 0.25

    def __init__(self) -> None:
        box = spaces.Box(-10.0, 10.0, (2,), np.float32)
        self.observation_space = spaces.Dict(
            {"observation": box, "achieved_goal": box, "desired_goal": box}
        )
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.point, self.goal, self.t = np.zeros(2), np.zeros(2), 0

    def compute_reward(self, achieved: np.ndarray, desired: np.ndarray, info: Any) -> np.ndarray:
        return -np.linalg.norm(achieved - desired, axis=-1)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        self.point = self.np_random.uniform(-1, 1, 2)
        self.goal = self.point + self.np_random.uniform(-2, 2, 2)
        self.t = 0
        return self._obs(), {"is_success": False}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        self.point = self.point + self.STEP * np.clip(action, -1, 1)
        self.t += 1
        distance = float(np.linalg.norm(self.point - self.goal))
        info = {"is_success": distance < 0.2, "distance": distance}
        return self._obs(), -distance, False, self.t >= 25, info

    def _obs(self) -> dict[str, np.ndarray]:
        point = self.point.astype(np.float32)
        return {
            "observation": point,
            "achieved_goal": point,
            "desired_goal": self.goal.astype(np.float32),
        }


@pytest.fixture(scope="module")
def open_model() -> DynamicsEnsemble:
    states, actions, next_states = collect_transitions(OpenPointEnv(), 3000, seed=0)
    th.manual_seed(0)  # the members' initial weights
    model = DynamicsEnsemble(DynamicsConfig(2, 2, n_models=3, net_arch=[64, 64]))
    losses = model.fit(states, actions, next_states, epochs=30, seed=0)
    assert losses[-1] < 0.1 * losses[0]
    return model


def test_ensemble_learns_the_dynamics(open_model: DynamicsEnsemble) -> None:
    states, actions, next_states = collect_transitions(OpenPointEnv(), 500, seed=1)
    with th.no_grad():
        predicted = open_model(th.as_tensor(states), th.as_tensor(actions)).numpy()
    error = np.abs(predicted - next_states).max()
    assert error < 0.03, error  # steps are up to 0.35 long


def test_sampled_propagation_gives_each_member_its_block(open_model: DynamicsEnsemble) -> None:
    states, actions = th.randn(10, 2), th.rand(10, 2) * 2 - 1
    with th.no_grad():
        sampled = open_model.sampled_forward(states, actions)
        for rows, member in zip(th.arange(10).tensor_split(3), range(3), strict=True):
            alone = DynamicsEnsemble(DynamicsConfig(2, 2, n_models=1, net_arch=[64, 64]))
            alone.load_state_dict(
                {
                    key.replace(f"members.{member}.", "members.0."): value
                    for key, value in open_model.state_dict().items()
                    if not key.startswith("members.") or key.startswith(f"members.{member}.")
                }
            )
            np.testing.assert_allclose(sampled[rows], alone(states[rows], actions[rows]), rtol=1e-6)
            # with one member, sampled and mean propagation are the same model
            np.testing.assert_allclose(
                alone.sampled_forward(states, actions), alone(states, actions), rtol=1e-6
            )


@pytest.mark.parametrize("propagation", ["sampled", "mean"])
def test_every_env_gets_its_own_best_sequence(
    open_model: DynamicsEnsemble, propagation: str
) -> None:
    """Planning three envs at once gives each the action it gets planned alone."""
    space = spaces.Box(-1.0, 1.0, (2,), np.float32)
    states = np.array([[0.0, 0.0], [1.0, 1.0], [-1.0, 0.5]], np.float32)
    goals = states + np.array([[3.0, 0.0], [0.0, -3.0], [-2.1, 2.1]], np.float32)  # 3 apart
    actions = RandomShootingMPC(
        open_model, space, horizon=4, n_sequences=300, propagation=propagation, seed=0
    ).plan(states, goals)
    direction = (goals - states) / np.linalg.norm(goals - states, axis=1, keepdims=True)
    cosine = (actions * direction).sum(axis=1) / np.linalg.norm(actions, axis=1)
    assert (cosine > 0.5).all(), cosine  # each heads for its own goal, none for another's


def test_mpc_reaches_goals_in_the_open(open_model: DynamicsEnsemble) -> None:
    env = make_vec_env(OpenPointEnv, n_envs=2, seed=3)
    mpc = RandomShootingMPC(open_model, env.action_space, horizon=8, n_sequences=1000, seed=0)
    result = evaluate_goal_policy(mpc, env, 10, seed=3)
    # it gets there (it then jitters around the goal: only the final distance is scored);
    # measured over four initial weights of the model: 70-100% of the 10 episodes
    reached = np.mean([step is not None for step in result["first_success_steps"]])
    assert reached >= 0.7, result
    single = {key: value[0] for key, value in env.reset().items()}
    assert mpc.predict(single)[0].shape == (2,)


class OpenPointDynamics(DynamicsEnsemble):
    """``OpenPointEnv``'s true dynamics in the model's place."""

    def __init__(self) -> None:
        super().__init__(DynamicsConfig(2, 2, n_models=1, net_arch=[]))

    def forward(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return states + OpenPointEnv.STEP * actions.clamp(-1.0, 1.0)

    sampled_forward = forward


def test_mpc_with_the_true_dynamics_reaches_every_goal() -> None:
    env = make_vec_env(OpenPointEnv, n_envs=2, seed=0)
    mpc = RandomShootingMPC(OpenPointDynamics(), env.action_space, horizon=4, n_sequences=200)
    result = evaluate_goal_policy(mpc, env, 10, seed=0)
    # Every episode gets within 0.2 of its goal (up to 2.8 away, 0.25 a step); measured on
    # seeds 0-3: all 10 reached, 20-50% still within 0.2 at the end, final distance 0.24-0.28
    assert all(step is not None for step in result["first_success_steps"]), result
    assert result["final_distance"] < 0.35, result


def test_mpc_runs_through_the_shared_evaluation_on_the_pointmass() -> None:
    states, actions, next_states = collect_transitions(
        gym.make("ptp/PointmassUWall-v0"), 500, seed=0
    )
    model = DynamicsEnsemble(DynamicsConfig(2, 2, n_models=2, net_arch=[16]))
    model.fit(states, actions, next_states, epochs=2)
    env = make_vec_env("ptp/PointmassUWall-Test-v0", n_envs=1, seed=0)
    mpc = RandomShootingMPC(model, env.action_space, horizon=5, n_sequences=50, seed=0)
    result = evaluate_goal_policy(mpc, env, 1, seed=0)
    assert result["n_episodes"] == 1 and np.isfinite(result["final_distance"])


def test_save_load_and_bad_input(open_model: DynamicsEnsemble, tmp_path: Path) -> None:
    loaded = DynamicsEnsemble.load(open_model.save(tmp_path / "dynamics"))
    states, actions = th.randn(5, 2), th.rand(5, 2) * 2 - 1
    assert th.equal(loaded(states, actions), open_model(states, actions))
    with pytest.raises(ValueError, match="expected states"):
        open_model.fit(np.zeros((4, 2)), np.zeros((4, 3)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="NaN"):
        open_model.fit(np.full((4, 2), np.nan), np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="does not fit"):
        RandomShootingMPC(open_model, spaces.Box(-1, 1, (3,)))
    with pytest.raises(ValueError, match=">= 1"):
        RandomShootingMPC(open_model, spaces.Box(-1, 1, (2,)), horizon=0)
    with pytest.raises(ValueError, match="propagation"):
        RandomShootingMPC(open_model, spaces.Box(-1, 1, (2,)), propagation="average")


def test_the_runners_mpc_learner_resumes_from_its_checkpoint(tmp_path: Path) -> None:
    """``MPCLearner`` saved and loaded with its transitions acts the same and goes on
    collecting; with 2 envs it keeps and counts every transition it collects."""
    settings: dict[str, Any] = dict(n_models=2, net_arch=[16], epochs=2, n_sequences=16, horizon=3)
    learner = MPCLearner(make_vec_env("ptp/PointmassUWall-v0", n_envs=1, seed=0), **settings)
    learner.learn(50)
    learner.save(tmp_path / "model.pt")
    learner.save_replay_buffer(tmp_path / "buffer.npz")
    loaded = MPCLearner.load(tmp_path / "model.pt", make_vec_env("ptp/PointmassUWall-v0", seed=1))
    loaded.load_replay_buffer(tmp_path / "buffer.npz")
    obs = make_vec_env("ptp/PointmassUWall-v0", seed=2).reset()
    assert np.array_equal(loaded.predict(obs)[0], learner.predict(obs)[0])
    before = {key: value.copy() for key, value in loaded.transitions.items()}
    loaded.learn(30)
    assert loaded.num_timesteps == 80
    for key, rows in loaded.transitions.items():
        assert rows.shape[0] == 80 and np.array_equal(rows[:50], before[key])

    two = MPCLearner(make_vec_env("ptp/PointmassUWall-v0", n_envs=2, seed=0), **settings)
    two.learn(9)  # 5 steps of both envs
    assert two.num_timesteps == 10 and two.transitions["states"].shape == (10, 2)
    # Row 2k + i is env i's k-th step: its next state is where env i's next step starts.
    states, next_states = two.transitions["states"], two.transitions["next_states"]
    assert np.allclose(next_states[:-2], states[2:])


def test_the_runners_mpc_learner_fits_the_same_model_whatever_the_process_drew_before() -> None:
    """A seeded ``MPCLearner`` is reproducible: its ensemble's initial weights do not
    depend on torch's global generator, which it leaves as it found it."""
    settings: dict[str, Any] = dict(n_models=2, net_arch=[16], epochs=1, n_sequences=16, horizon=3)
    fitted = []
    for draws in (0, 5):
        th.rand(draws)  # another history of the process's global generator
        learner = MPCLearner(make_vec_env("ptp/PointmassUWall-v0", seed=0), seed=3, **settings)
        state = th.random.get_rng_state()
        learner.learn(40)
        assert th.equal(th.random.get_rng_state(), state)
        fitted.append(learner.dynamics.state_dict())
    assert all(th.equal(fitted[0][key], fitted[1][key]) for key in fitted[0])
