"""Random-shooting MPC with a learned dynamics model: the pure model-based baseline of the
paper's Figure 1. At every step it draws random action sequences, rolls them out through
the model (all envs and sequences in one torch batch), scores each by the final distance
to the goal and takes the first action of the best; SB3's ``predict`` interface, so the
same evaluation code runs it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces

from sb3_ptp.mpc.dynamics import DynamicsEnsemble

#: How a rollout goes through the ensemble (:class:`RandomShootingMPC`'s ``propagation``).
PROPAGATIONS = ("sampled", "mean")


def collect_transitions(
    env: gym.Env, n_steps: int, seed: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n_steps`` random-action transitions ``(states, actions, next_states)`` of a goal
    env (its ``observation`` entry), resetting at episode ends."""
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    states, actions, next_states = [], [], []
    for _ in range(n_steps):
        action = env.action_space.sample()
        next_obs, _, terminated, truncated, _ = env.step(action)
        states.append(obs["observation"])
        actions.append(action)
        next_states.append(next_obs["observation"])
        obs = env.reset()[0] if terminated or truncated else next_obs
    return np.array(states), np.array(actions), np.array(next_states)


class RandomShootingMPC:
    """Replan every step by random shooting through ``dynamics``.

    :param dynamics: the learned model
    :param action_space: the env's Box action space (sequences are drawn uniformly in it)
    :param horizon: steps of each action sequence
    :param n_sequences: sequences per env and step
    :param state_to_goal: the achieved goal of a batch of states (default: the state)
    :param propagation: ``"sampled"``: each member rolls out its share of every env's
        sequences (:meth:`DynamicsEnsemble.sampled_forward`); ``"mean"``: every sequence
        through the ensemble's mean (``n_models`` times the arithmetic)
    :param seed: seed of the sequence draws
    """

    def __init__(
        self,
        dynamics: DynamicsEnsemble,
        action_space: spaces.Box,
        horizon: int = 15,
        n_sequences: int = 1000,
        state_to_goal: Callable[[th.Tensor], th.Tensor] | None = None,
        propagation: str = "sampled",
        seed: int | None = None,
    ) -> None:
        if horizon < 1 or n_sequences < 1:
            raise ValueError(f"horizon and n_sequences must be >= 1, got {horizon}, {n_sequences}")
        if propagation not in PROPAGATIONS:
            raise ValueError(f"propagation must be one of {PROPAGATIONS}, got {propagation!r}")
        if not isinstance(action_space, spaces.Box) or action_space.shape != (
            dynamics.config.action_dim,
        ):
            raise ValueError(f"action space {action_space} does not fit the model's actions")
        self.dynamics = dynamics.eval()
        self.action_space = action_space
        self.horizon = horizon
        self.n_sequences = n_sequences
        self.state_to_goal = state_to_goal or (lambda states: states)
        self._step = dynamics.sampled_forward if propagation == "sampled" else dynamics.forward
        self._low = th.as_tensor(action_space.low, dtype=th.float32)
        self._high = th.as_tensor(action_space.high, dtype=th.float32)
        self._generator = th.Generator().manual_seed(0 if seed is None else seed)

    @th.no_grad()
    def plan(self, states: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """The best first action for each of ``states`` ``(n, state_dim)`` towards
        ``goals`` ``(n, goal_dim)``: minimum predicted final distance."""
        n, m = len(states), self.n_sequences
        # Row j * n + i is sequence j of env i: the members' contiguous blocks of rows
        # (sampled propagation) then share out every env's sequences.
        shape = (m * n, self.horizon, len(self._low))
        sequences = self._low + (self._high - self._low) * th.rand(shape, generator=self._generator)
        predicted = th.as_tensor(states, dtype=th.float32).repeat(m, 1)
        for step in range(self.horizon):
            predicted = self._step(predicted, sequences[:, step])
        goal = th.as_tensor(goals, dtype=th.float32).repeat(m, 1)
        distances = (self.state_to_goal(predicted) - goal).norm(dim=-1).reshape(m, n)
        best = distances.argmin(dim=0)
        return sequences.reshape(m, n, *shape[1:])[best, th.arange(n), 0].numpy()

    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """SB3's ``predict`` for one or a batch of goal-env observations."""
        states = np.asarray(observation["observation"], dtype=np.float32)
        single = states.ndim == 1
        goals = np.asarray(observation["desired_goal"], dtype=np.float32)
        actions = self.plan(np.atleast_2d(states), np.atleast_2d(goals))
        return (actions[0] if single else actions), None
