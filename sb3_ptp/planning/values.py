"""Value adapters: ``V(s, g, T)`` for the planner (paper Eq. 3) from a goal-conditioned model.

An adapter answers two questions for ``PlanningWrapper``: how much value a batch of
(state, goal) pairs has with ``T`` steps to go, and what observation the low-level
policy should get to pursue a sub-goal with a given number of steps left.

- TDM: ``V(s, g, tau) = model.value(s, g, tau)`` (summed over goal dimensions when the
  critic is vectorized), and the policy is told the steps left (``tau``).
- TD3 / DDPG / SAC trained with HER: ``V(s, g) = Q(s, pi(s, g), g)`` (first critic);
  these values have no horizon, so ``T`` is ignored.
- Any callable ``fn(observation, achieved_goal, desired_goal, horizon) -> values``
  (e.g. an oracle) through ``FunctionValue``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_ptp.tdm import TDM
from sb3_ptp.tdm.policies import TAU_KEY

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")
ValueFunction = Callable[[np.ndarray, np.ndarray, np.ndarray, int | np.ndarray], np.ndarray]


def check_goal_conditioned(observation_space: spaces.Space) -> spaces.Dict:
    """Return ``observation_space`` if it is a goal-conditioned Dict space, else raise."""
    if not isinstance(observation_space, spaces.Dict) or not set(GOAL_KEYS) <= set(
        observation_space.spaces
    ):
        raise TypeError(
            "PlanningWrapper needs a goal-conditioned model: its observation space must be a "
            f"Dict with keys {GOAL_KEYS}, got {observation_space}"
        )
    for key in GOAL_KEYS:
        if not isinstance(observation_space[key], spaces.Box):
            raise TypeError(
                f"observation_space[{key!r}] must be a Box, got {observation_space[key]}"
            )
    if observation_space["achieved_goal"].shape != observation_space["desired_goal"].shape:
        raise TypeError("achieved_goal and desired_goal must have the same shape")
    return observation_space


class ValueAdapter(ABC):
    """Value ``V(s, g, T)`` of a goal-conditioned model and its policy's observation.

    :param observation_space: the model's goal-conditioned Dict observation space
    """

    #: the longest segment (in steps) the value can judge; None: any
    max_horizon: int | None = None
    #: whether the value depends on the horizon (needed by ``adaptive_horizon``)
    has_horizon: bool = True

    def __init__(self, observation_space: spaces.Space) -> None:
        self.observation_space = check_goal_conditioned(observation_space)

    @abstractmethod
    def values(
        self,
        observation: np.ndarray,
        achieved_goal: np.ndarray,
        desired_goal: np.ndarray,
        horizon: int | np.ndarray,
    ) -> np.ndarray:
        """Values of ``n`` (state, goal) pairs with ``horizon`` steps to go (one for all, or
        one per pair), shape ``(n,)``."""

    def policy_observation(
        self, observation: dict[str, np.ndarray], goals: np.ndarray, steps_left: np.ndarray
    ) -> dict[str, np.ndarray]:
        """The batched observation that makes the policy pursue ``goals`` ``(n, goal_dim)``
        with ``steps_left`` ``(n,)`` steps to go (default: replace ``desired_goal``)."""
        policy_obs = dict(observation)
        policy_obs["desired_goal"] = goals.astype(observation["desired_goal"].dtype)
        return policy_obs


class FunctionValue(ValueAdapter):
    """A plain function as the value: ``fn(observation, achieved_goal, desired_goal,
    horizon) -> (n,)`` on numpy batches (an oracle, or a hand-written model); ``horizon``
    is an int, or an ``(n,)`` array of per-pair horizons (``adaptive_horizon``)."""

    def __init__(self, fn: ValueFunction, observation_space: spaces.Space) -> None:
        super().__init__(observation_space)
        self.fn = fn

    def values(
        self,
        observation: np.ndarray,
        achieved_goal: np.ndarray,
        desired_goal: np.ndarray,
        horizon: int | np.ndarray,
    ) -> np.ndarray:
        return np.asarray(self.fn(observation, achieved_goal, desired_goal, horizon), float)


class _TorchValue(ValueAdapter):
    """Shared numpy <-> torch plumbing for adapters around SB3 networks."""

    def __init__(self, model: BaseAlgorithm) -> None:
        super().__init__(model.observation_space)
        self.model = model
        self.device = model.device

    def _tensor(self, array: np.ndarray) -> th.Tensor:
        return th.as_tensor(np.array(array, dtype=np.float32), device=self.device)

    def _obs(
        self, observation: np.ndarray, achieved_goal: np.ndarray, desired_goal: np.ndarray
    ) -> dict[str, th.Tensor]:
        return {
            "observation": self._tensor(observation),
            "achieved_goal": self._tensor(achieved_goal),
            "desired_goal": self._tensor(desired_goal),
        }


class HerValue(_TorchValue):
    """``V(s, g) = Q1(s, pi(s, g), g)`` for TD3, DDPG and SAC trained with HER.

    Their critics have no horizon input, so ``horizon`` is ignored (the planner then
    spreads sub-goals by value alone).
    """

    has_horizon = False

    def __init__(self, model: TD3 | SAC) -> None:
        super().__init__(model)
        extra = set(self.observation_space.spaces) - set(GOAL_KEYS)
        if extra:
            raise TypeError(f"cannot build Q(s, pi(s, g), g) with observation keys {sorted(extra)}")
        self._is_sac = isinstance(model, SAC)

    def values(
        self,
        observation: np.ndarray,
        achieved_goal: np.ndarray,
        desired_goal: np.ndarray,
        horizon: int | np.ndarray,
    ) -> np.ndarray:
        obs = self._obs(observation, achieved_goal, desired_goal)
        policy = self.model.policy
        with th.inference_mode():
            actions = policy.actor(obs, deterministic=True) if self._is_sac else policy.actor(obs)
            q_values = policy.critic.q1_forward(obs, actions)
        return q_values.reshape(-1).cpu().numpy().astype(float)


class TDMValue(_TorchValue):
    """``V(s, g, T) = TDM.value(s, g, tau = T - 1)`` (paper Eq. 1), and the steps left
    given to the policy as its ``"tau"`` entry.

    TDM's ``tau`` counts the steps left after the current one (the reward comes when
    ``tau == 0``), so ``T`` steps to go is ``tau = T - 1``.

    :param model: the trained TDM
    :param reduction: how vectorized values become scalars: ``"sum"`` (minus the L1
        distance the policy expects to remain) or ``"norm"`` (minus its Euclidean norm)
    """

    def __init__(self, model: TDM, reduction: str = "sum") -> None:
        super().__init__(model)
        if reduction not in ("sum", "norm"):
            raise ValueError(f"reduction must be 'sum' or 'norm', got {reduction!r}")
        self.reduction = reduction
        self.max_horizon = model.max_tau + 1

    def values(
        self,
        observation: np.ndarray,
        achieved_goal: np.ndarray,
        desired_goal: np.ndarray,
        horizon: int | np.ndarray,
    ) -> np.ndarray:
        with th.inference_mode():
            values = self.model.value(
                self._tensor(observation),
                self._tensor(desired_goal),
                self._tensor(np.asarray(horizon) - 1),
                self.reduction,
            )
        return values.cpu().numpy().astype(float)

    def policy_observation(
        self, observation: dict[str, np.ndarray], goals: np.ndarray, steps_left: np.ndarray
    ) -> dict[str, np.ndarray]:
        policy_obs = super().policy_observation(observation, goals, steps_left)
        policy_obs[TAU_KEY] = (steps_left - 1).astype(np.float32)[:, None]
        return policy_obs


def make_value_adapter(model: Any) -> ValueAdapter:
    """The value adapter for ``model``: TDM, or TD3 / DDPG / SAC trained with HER.

    :raises TypeError: for any other model, or one without a goal-conditioned Dict
        observation space
    """
    if isinstance(model, TDM):
        return TDMValue(model)
    if isinstance(model, (TD3, SAC)):  # DDPG is a TD3 subclass
        check_goal_conditioned(model.observation_space)
        return HerValue(model)
    raise TypeError(
        "PlanningWrapper needs V(s, g, T) from the model: pass an sb3_ptp.TDM, or a TD3, "
        "DDPG or SAC trained on a goal-conditioned Dict observation space (HER), or give "
        f"value_fn= explicitly; got {type(model).__name__}"
    )
