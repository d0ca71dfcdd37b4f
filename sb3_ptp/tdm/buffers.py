"""TDM replay buffer: HER storage, tau resampled and goals relabelled per sampled transition."""

from __future__ import annotations

import copy
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_ptp.common.goal_env import tdm_reward, vector_reward_dim
from sb3_ptp.tdm.policies import TAU_KEY

#: Relabelling strategies, in the order of their integer codes.
RELABEL_STRATEGIES = ("rollout", "env", "buffer", "future")
#: Reference ratios (SPEC.md): 20% rollout goal, 20% env goal distribution,
#: 20% any achieved state in the buffer, 40% a future state of the same trajectory.
DEFAULT_RELABEL_RATIOS = {"rollout": 0.2, "env": 0.2, "buffer": 0.2, "future": 0.4}
#: env goals drawn per ``sample_goals`` call (:meth:`TDMReplayBuffer._env_goals`)
ENV_GOAL_CHUNK = 1024
#: what a buffer knows of no env yet (:meth:`TDMReplayBuffer._ask_env` fills it per env)
NO_ENV_FACTS: dict[str, Any] = {
    "_facts_env": None,
    "_reward_dim": None,
    "_env_samples_goals": False,
    "_goal_chunk": None,
    "_goal_cursor": 0,
}


def check_relabel_ratios(ratios: dict[str, float]) -> np.ndarray:
    """Validate ``ratios`` (strategy -> probability) and return them in strategy order."""
    unknown = set(ratios) - set(RELABEL_STRATEGIES)
    if unknown:
        raise ValueError(
            f"Unknown relabelling strategies {sorted(unknown)}; use {RELABEL_STRATEGIES}."
        )
    probs = np.array([float(ratios.get(name, 0.0)) for name in RELABEL_STRATEGIES])
    if (probs < 0).any() or not np.isclose(probs.sum(), 1.0):
        raise ValueError(f"Relabelling ratios must be >= 0 and sum to 1, got {ratios}.")
    return probs / probs.sum()


class TDMReplayBufferSamples(NamedTuple):
    """A TDM minibatch: observations carry the relabelled goal and a ``"tau"`` entry."""

    observations: dict[str, th.Tensor]
    actions: th.Tensor
    next_observations: dict[str, th.Tensor]
    dones: th.Tensor
    rewards: th.Tensor

    def split(self, size: int) -> list[TDMReplayBufferSamples]:
        """Consecutive minibatches of ``size`` transitions (views, no copies)."""
        n = len(self.actions)
        return [
            TDMReplayBufferSamples(
                observations={key: value[i : i + size] for key, value in self.observations.items()},
                actions=self.actions[i : i + size],
                next_observations={
                    key: value[i : i + size] for key, value in self.next_observations.items()
                },
                dones=self.dones[i : i + size],
                rewards=self.rewards[i : i + size],
            )
            for i in range(0, n, size)
        ]


class TDMReplayBuffer(HerReplayBuffer):
    """Replay buffer for temporal difference models (Pong et al., 2018).

    Stores whole episodes like SB3's :class:`HerReplayBuffer` (its episode bookkeeping,
    truncation and pickling are reused). Every sampled transition gets

    - a fresh remaining horizon ``tau ~ U{0, ..., max_tau}``; the next observation has
      ``tau - 1`` (clipped at 0);
    - a goal from one of four strategies, drawn per transition with ``relabel_ratios``:
      ``rollout`` (the goal of the episode), ``env`` (a fresh goal of the env's goal
      distribution, ``env.sample_goals(n)``; without that method, the desired goal of a
      random stored transition, i.e. the empirical goal distribution), ``buffer`` (the
      achieved goal of any stored transition) and ``future`` (an achieved goal of the same
      episode at or after the transition, as SB3's inclusive ``future``);
    - the TDM reward and terminal recomputed for that goal and tau (paper Eq. 2): terminal
      iff ``tau == 0`` (or a true env termination), reward only then.

    :param buffer_size: number of transitions stored (SB3 splits it over the envs)
    :param observation_space: the goal env's Dict observation space
    :param action_space: action space
    :param env: the training VecEnv (for ``compute_reward`` and ``sample_goals``)
    :param device: torch device of the samples
    :param n_envs: number of parallel envs
    :param optimize_memory_usage: unsupported (as for HER)
    :param handle_timeout_termination: time-limit ends are not terminal
    :param max_tau: largest remaining horizon
    :param vectorized: per-dimension rewards ``-|achieved - desired|``; else the env's
        scalar ``compute_reward``
    :param relabel_ratios: probability of each strategy (must sum to 1)
    :param reward_scale: factor applied to the TDM reward
    :param copy_info_dict: store info dicts and pass them to ``compute_reward``
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        env: VecEnv,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        max_tau: int = 25,
        vectorized: bool = True,
        relabel_ratios: dict[str, float] | None = None,
        reward_scale: float = 1.0,
        copy_info_dict: bool = False,
    ) -> None:
        if max_tau < 1:
            raise ValueError(f"max_tau must be >= 1, got {max_tau}.")
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            env,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=optimize_memory_usage,
            handle_timeout_termination=handle_timeout_termination,
            copy_info_dict=copy_info_dict,
        )
        self.max_tau = max_tau
        self.vectorized = vectorized
        self.relabel_ratios = dict(
            DEFAULT_RELABEL_RATIOS if relabel_ratios is None else relabel_ratios
        )
        self.relabel_probs = check_relabel_ratios(self.relabel_ratios)
        self._relabel_cdf = np.cumsum(self.relabel_probs)
        self.reward_scale = reward_scale
        self.__dict__.update(NO_ENV_FACTS)
        self._complete_witness: int | None = None

    def __getstate__(self) -> dict[str, Any]:
        """The buffer without its env (as ``HerReplayBuffer`` saves itself): envs need
        not pickle, and a saved buffer is loaded with ``set_env``."""
        state = super().__getstate__()
        return {**state, **NO_ENV_FACTS}

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore a pickled buffer; what it knew of its env is asked again (the state of
        an older version may hold other such keys, or none)."""
        super().__setstate__({**state, **NO_ENV_FACTS})
        self._complete_witness = None

    def _ask_env(self) -> None:
        """Ask a new env, once, what sampling needs of it (its per-dimension reward size,
        whether it samples goals), and drop the goals drawn from the previous one."""
        assert self.env is not None, "Call set_env() before sampling."
        if self._facts_env is not self.env:
            self._reward_dim = vector_reward_dim(self.env)
            self._env_samples_goals = self.env.has_attr("sample_goals")
            self._goal_chunk, self._goal_cursor = None, 0
            self._facts_env = self.env

    def has_complete_episode(self) -> bool:
        """Whether some stored episode is complete (relabelling draws from those only).

        A scan of the whole buffer (about 0.25 ms for a million transitions, 4% of a TDM
        update) remembers the most recently written complete transition; later calls
        check only that one, which stays valid for about a lap of the buffer, and scan
        again once it is overwritten.
        """
        lengths = self.ep_length.reshape(-1)
        witness = self._complete_witness
        if witness is not None and lengths[witness] > 0:
            return True
        complete = np.flatnonzero(lengths)
        if len(complete) == 0:
            self._complete_witness = None
            return False
        age = (self.pos - 1 - complete // self.n_envs) % self.buffer_size
        self._complete_witness = int(complete[np.argmin(age)])
        return True

    def _sample_transitions(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` uniform draws among transitions of complete episodes: (batch, env) indices.

        Draws over the filled part of the buffer and redraws the few that fall in an
        unfinished or overwritten episode (rejection sampling keeps the draw uniform and
        avoids scanning the whole buffer at every step).
        """
        upper = (self.buffer_size if self.full else self.pos) * self.n_envs
        flat = np.random.randint(0, max(upper, 1), size=n)
        invalid = self.ep_length.reshape(-1)[flat] == 0
        while invalid.any():
            if invalid.all() and not self.has_complete_episode():
                raise RuntimeError(
                    "Unable to sample before the end of the first episode: choose learning_starts "
                    "greater than the episode length."
                )
            flat[invalid] = np.random.randint(0, upper, size=int(invalid.sum()))
            invalid = self.ep_length.reshape(-1)[flat] == 0
        return np.divmod(flat, self.n_envs)

    def _env_goals(self, n: int) -> np.ndarray:
        """``n`` goals of the env's goal distribution (see the class docstring).

        ``sample_goals`` is called for :data:`ENV_GOAL_CHUNK` goals at a time and each goal
        is used once, in order: the same independent draws as one call per minibatch, at
        a fraction of the calls (through a VecEnv, a call costs more than the draws).
        """
        self._ask_env()
        if not self._env_samples_goals:
            batch_indices, env_indices = self._sample_transitions(n)
            return self.observations["desired_goal"][batch_indices, env_indices]
        parts = []
        while n > 0:
            if self._goal_chunk is None or self._goal_cursor == len(self._goal_chunk):
                size = max(n, ENV_GOAL_CHUNK)
                chunk = self.env.env_method("sample_goals", size, indices=[0])[0]
                self._goal_chunk, self._goal_cursor = np.asarray(chunk), 0
            taken = self._goal_chunk[self._goal_cursor : self._goal_cursor + n]
            self._goal_cursor += len(taken)
            n -= len(taken)
            parts.append(taken)
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def relabel_goals(
        self, batch_indices: np.ndarray, env_indices: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """New goals for the given transitions and the strategy code of each.

        :return: goals, shape (batch, goal_dim); strategy index into
            :data:`RELABEL_STRATEGIES`, shape (batch,)
        """
        n = len(batch_indices)
        strategy = np.searchsorted(self._relabel_cdf, np.random.random(n), side="right")
        strategy = np.minimum(strategy, len(RELABEL_STRATEGIES) - 1)
        goals = self.observations["desired_goal"][batch_indices, env_indices].copy()
        achieved = self.next_observations["achieved_goal"]

        chosen = strategy == RELABEL_STRATEGIES.index("future")
        if chosen.any():
            rows, envs = batch_indices[chosen], env_indices[chosen]
            start = self.ep_start[rows, envs]
            offset = (rows - start) % self.buffer_size
            future = np.random.randint(offset, self.ep_length[rows, envs])
            goals[chosen] = achieved[(start + future) % self.buffer_size, envs]

        chosen = strategy == RELABEL_STRATEGIES.index("buffer")
        if chosen.any():
            goals[chosen] = achieved[self._sample_transitions(int(chosen.sum()))]

        chosen = strategy == RELABEL_STRATEGIES.index("env")
        if chosen.any():
            goals[chosen] = self._env_goals(int(chosen.sum()))
        return goals, strategy

    @property
    def reward_dim(self) -> int | None:
        """Per-dimension rewards of the env's ``vector_reward`` (None: the goal's own)."""
        if self.env is None:
            return None
        self._ask_env()
        return self._reward_dim

    def _vector_reward(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """The env's batched ``vector_reward`` (first env; all envs are alike)."""
        assert self.env is not None, "Call set_env() before sampling."
        rewards = self.env.env_method("vector_reward", achieved, desired, indices=[0])[0]
        return np.asarray(rewards, dtype=np.float32)

    def _compute_reward(self, achieved: np.ndarray, desired: np.ndarray, infos: Any) -> np.ndarray:
        """The env's batched ``compute_reward`` (first env; all envs are alike)."""
        assert self.env is not None, "Call set_env() before sampling."
        rewards = self.env.env_method("compute_reward", achieved, desired, infos, indices=[0])[0]
        return np.asarray(rewards, dtype=np.float32)

    def sample(  # type: ignore[override]
        self, batch_size: int, env: VecNormalize | None = None
    ) -> TDMReplayBufferSamples:
        """A relabelled minibatch (see the class docstring).

        :param batch_size: number of transitions
        :param env: VecNormalize to normalise observations (goals are relabelled and
            rewarded before normalisation)
        """
        batch_indices, env_indices = self._sample_transitions(batch_size)
        goals, _ = self.relabel_goals(batch_indices, env_indices)
        obs, next_obs = (
            {
                key: goals if key == "desired_goal" else value[batch_indices, env_indices]
                for key, value in stored.items()
            }
            for stored in (self.observations, self.next_observations)
        )
        tau = np.random.randint(0, self.max_tau + 1, size=batch_size)
        infos = self.infos[batch_indices, env_indices] if self.copy_info_dict else None
        rewards, terminals = tdm_reward(
            next_obs["achieved_goal"],
            goals,
            tau,
            vectorized=self.vectorized,
            compute_reward=self._compute_reward,
            infos=copy.deepcopy(list(infos)) if infos is not None else None,
            reward_scale=self.reward_scale,
            vector_reward=self._vector_reward if self.reward_dim is not None else None,
            reward_dim=self.reward_dim,
        )
        env_done = self.dones[batch_indices, env_indices] * (
            1 - self.timeouts[batch_indices, env_indices]
        )
        dones = np.maximum(terminals, env_done.reshape(-1, 1).astype(np.float32))
        obs[TAU_KEY] = tau.astype(np.float32).reshape(-1, 1)
        next_obs[TAU_KEY] = np.maximum(obs[TAU_KEY] - 1.0, 0.0)
        obs = self._normalize_obs(obs, env)  # type: ignore[assignment]
        next_obs = self._normalize_obs(next_obs, env)  # type: ignore[assignment]
        # Every array here is a fresh copy (fancy indexing, new results), so the tensors
        # may share their memory, except the goals that both dicts hold.
        next_obs["desired_goal"] = next_obs["desired_goal"].copy()
        return TDMReplayBufferSamples(
            observations={key: self.to_torch(value, copy=False) for key, value in obs.items()},
            actions=self.to_torch(self.actions[batch_indices, env_indices], copy=False),
            next_observations={
                key: self.to_torch(value, copy=False) for key, value in next_obs.items()
            },
            dones=self.to_torch(dones, copy=False),
            rewards=self.to_torch(rewards, copy=False),
        )
