"""The MPC baseline as a learner the runner can train in chunks, checkpoint and resume like
an SB3 model: its "replay buffer" is the random-action transitions collected so far, and
``learn`` collects more of them and refits the dynamics ensemble on all of them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from sb3_ptp.mpc import DynamicsConfig, DynamicsEnsemble, RandomShootingMPC

TRANSITION_KEYS = ("states", "actions", "next_states")


class MPCLearner:
    """Random-shooting MPC (``sb3_ptp.mpc``) on a dynamics ensemble fitted to random-action
    transitions of ``env``, with the parts of SB3's interface the runner uses (``learn``,
    ``num_timesteps``, ``predict``, ``save`` / ``load`` and the replay buffer's pair).

    :param env: the training VecEnv (a goal env: its ``observation`` entry is the state)
    :param n_models: ensemble members
    :param net_arch: hidden layers of each member
    :param epochs: training epochs of every refit
    :param batch_size: minibatch size of the fit
    :param learning_rate: Adam's learning rate of the fit
    :param horizon: MPC's planning horizon (steps)
    :param n_sequences: random action sequences scored per step
    :param propagation: how a rollout goes through the ensemble
        (:class:`~sb3_ptp.mpc.RandomShootingMPC`)
    :param seed: seed of the random actions, the fit and MPC's draws
    """

    def __init__(
        self,
        env: VecEnv,
        n_models: int = 5,
        net_arch: list[int] | None = None,
        epochs: int = 50,
        batch_size: int = 256,
        learning_rate: float = 1e-3,
        horizon: int = 15,
        n_sequences: int = 1000,
        propagation: str = "sampled",
        seed: int = 0,
    ) -> None:
        if not isinstance(env.action_space, spaces.Box):
            raise ValueError(f"MPC needs a Box action space, got {env.action_space}")
        self.env = env
        state_space = env.observation_space["observation"]  # type: ignore[index]
        self.config = DynamicsConfig(
            state_dim=int(np.prod(state_space.shape)),
            action_dim=int(np.prod(env.action_space.shape)),
            n_models=n_models,
            net_arch=list(net_arch or [200, 200]),
        )
        self.fit_kwargs = dict(epochs=epochs, batch_size=batch_size, learning_rate=learning_rate)
        self.mpc_kwargs = dict(horizon=horizon, n_sequences=n_sequences, propagation=propagation)
        self.seed = seed
        self.num_timesteps = 0
        self.transitions = {
            key: np.zeros((0, dim), np.float32)
            for key, dim in zip(
                TRANSITION_KEYS,
                (self.config.state_dim, self.config.action_dim, self.config.state_dim),
            )
        }
        self.dynamics = self._fresh_ensemble()
        self._obs: dict[str, np.ndarray] | None = None
        self._planner = self._make_planner()

    def _fresh_ensemble(self) -> DynamicsEnsemble:
        """An untrained ensemble whose initial weights come from the seed alone, not from
        whatever the process drew from torch's global generator before (which is left as
        it was)."""
        with th.random.fork_rng():
            th.manual_seed(self.seed)
            return DynamicsEnsemble(self.config)

    def _make_planner(self) -> RandomShootingMPC:
        return RandomShootingMPC(
            self.dynamics,
            self.env.action_space,  # type: ignore[arg-type]
            seed=self.seed,
            **self.mpc_kwargs,  # type: ignore[arg-type]
        )

    def learn(self, total_timesteps: int, reset_num_timesteps: bool = False) -> MPCLearner:
        """Collect ``total_timesteps`` more random-action transitions (one per env step,
        as the other learners count them; with several envs, rounded up to a whole number
        of steps of all of them, as SB3 does), then refit a fresh ensemble on all of them."""
        if reset_num_timesteps:
            raise ValueError("MPCLearner only continues (reset_num_timesteps=False)")
        rng = np.random.default_rng([self.seed, self.num_timesteps])
        if self._obs is None:
            self._obs = self.env.reset()  # type: ignore[assignment]
        low, high = self.env.action_space.low, self.env.action_space.high  # type: ignore[union-attr]
        new: dict[str, list[np.ndarray]] = {key: [] for key in TRANSITION_KEYS}
        n_envs = self.env.num_envs
        for _ in range(-(-total_timesteps // n_envs)):
            actions = rng.uniform(low, high, (n_envs, *low.shape)).astype(np.float32)
            next_obs, _, dones, infos = self.env.step(actions)
            reached = next_obs["observation"].copy()
            for i in np.flatnonzero(dones):
                reached[i] = infos[i]["terminal_observation"]["observation"]
            new["states"].append(self._obs["observation"])
            new["actions"].append(actions)
            new["next_states"].append(reached)
            self._obs = next_obs
        for key, rows in new.items():
            stacked = np.concatenate(rows).reshape(-1, self.transitions[key].shape[1])
            self.transitions[key] = np.concatenate([self.transitions[key], stacked])
        self.num_timesteps += len(stacked)
        self.dynamics = self._fresh_ensemble()
        self.dynamics.fit(
            *(self.transitions[key] for key in TRANSITION_KEYS), seed=self.seed, **self.fit_kwargs
        )
        self._planner = self._make_planner()
        return self

    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """MPC's action for one or a batch of goal-env observations."""
        return self._planner.predict(observation, state, episode_start, deterministic)

    def save(self, path: str | Path) -> None:
        """The ensemble, its settings and the env-step count (not the transitions)."""
        th.save(
            {
                "config": vars(self.config),
                "fit_kwargs": self.fit_kwargs,
                "mpc_kwargs": self.mpc_kwargs,
                "seed": self.seed,
                "num_timesteps": self.num_timesteps,
                "state": self.dynamics.state_dict(),
            },
            path,
        )

    @classmethod
    def load(cls, path: str | Path, env: VecEnv) -> MPCLearner:
        """A learner saved by :meth:`save`, collecting on ``env`` from now on."""
        data = th.load(path, weights_only=True)
        config = data["config"]
        learner = cls(
            env,
            n_models=config["n_models"],
            net_arch=config["net_arch"],
            seed=data["seed"],
            **data["fit_kwargs"],
            **data["mpc_kwargs"],
        )
        learner.dynamics.load_state_dict(data["state"])
        learner.num_timesteps = data["num_timesteps"]
        learner._planner = learner._make_planner()
        return learner

    def save_replay_buffer(self, path: str | Path) -> None:
        """The transitions collected so far (``.npz``)."""
        with open(path, "wb") as file:
            np.savez(file, **self.transitions)

    def replay_buffer_nbytes(self, total_timesteps: int) -> int:
        """Bytes of the saved transitions after ``total_timesteps`` env steps."""
        dims = 2 * self.config.state_dim + self.config.action_dim
        return total_timesteps * dims * np.dtype(np.float32).itemsize

    def load_replay_buffer(self, path: str | Path) -> None:
        with np.load(path) as data:
            self.transitions = {key: data[key] for key in TRANSITION_KEYS}
