"""``PlanningWrapper``: sub-goal planning (paper Section 3, Eq. 3) around a goal-conditioned
SB3 model, behaving like an SB3 model (``predict``) so ``evaluate_policy`` works unchanged.

The wrapper composes parts with one job each (``docs/planning.md``):

- a value adapter (:mod:`sb3_ptp.planning.values`): ``V(s, g, T)`` and the policy's steps;
- a sub-goal space (:class:`~sb3_ptp.planning.space.SubgoalSpace`): bounds, validity,
  projection, seen states;
- a planner (:mod:`sb3_ptp.planning.planners`): the paper's K x T CEM, CEM over the
  number of steps, or graph search;
- a follower (:mod:`sb3_ptp.planning.follow`): how the policy pursues each sub-goal;
- a failure memory (:class:`~sb3_ptp.planning.failures.FailureMemory`).

and keeps the per-env state. Per step and env: plan where an episode starts, let the
follower choose the policy's target and horizon (replanning when it says so), then ask
the model for the action.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_ptp.planning.failures import FailureMemory
from sb3_ptp.planning.follow import EpisodeState, Follower
from sb3_ptp.planning.planners import GraphPlanner, PaperCEM, Planner, StepCEM, make_planner
from sb3_ptp.planning.plans import Plan, PlanStats
from sb3_ptp.planning.problem import PlanningProblem
from sb3_ptp.planning.space import SubgoalSpace
from sb3_ptp.planning.values import (
    GOAL_KEYS,
    FunctionValue,
    ValueAdapter,
    ValueFunction,
    check_goal_conditioned,
    make_value_adapter,
)

#: the episode length where neither the argument nor the model's env gives one
DEFAULT_EPISODE_STEPS = 100


def _time_limit(model: Any) -> int | None:
    """The time limit of the model's env, if it has an env with one."""
    env = model.get_env() if hasattr(model, "get_env") else None
    if env is None:
        return None
    spec = env.get_attr("spec", indices=[0])[0]
    return None if spec is None else spec.max_episode_steps


class PlanningWrapper:
    """Plan sub-goals for a goal-conditioned SB3 model (Planning TDM, Eq. 3).

    :param model: the trained goal-conditioned model (``sb3_ptp.TDM``, or TD3, DDPG or SAC
        trained with HER); only its ``predict`` and ``observation_space`` are used when
        ``value`` is given
    :param planner: a preset name, ``"graph"`` (default: :class:`GraphPlanner`), ``"cem"``
        (:class:`StepCEM`) or ``"paper"`` (:class:`PaperCEM`, the paper's K x T
        schedule), a mapping ``{"name": preset, **arguments}`` (:func:`make_planner`), or
        a :class:`Planner`. A preset that needs step counts around a value that has none
        (a dense-reward HER model) becomes ``"paper"``, and ``"graph"`` without seen states
        (no replay buffer) becomes ``"cem"``, each with a warning
    :param space: where sub-goals may lie (default: ``SubgoalSpace()``, everything taken
        from the model)
    :param follower: how the policy pursues each sub-goal (default: the planner's
        ``default_follower``)
    :param value: a :class:`ValueAdapter`, or a function ``fn(observation, achieved_goal,
        desired_goal, horizon) -> (n,)`` on numpy batches (it has no step counts: wrap it
        in ``FunctionValue`` with a ``steps_fn`` for the step planners); default derived
        from the model (:func:`make_value_adapter`)
    :param failures: remember segments that overran their budgets so that no later plan of
        the episode repeats them (True: ``FailureMemory()``), or a :class:`FailureMemory`
    :param episode_steps: the episode length the defaults are derived from (default: the
        time limit of the model's env, else 100)
    :param seed: seed of the planner's random generator
    """

    def __init__(
        self,
        model: Any,
        planner: str | Mapping[str, Any] | Planner = "graph",
        space: SubgoalSpace | None = None,
        follower: Follower | None = None,
        value: ValueAdapter | ValueFunction | None = None,
        failures: bool | FailureMemory = True,
        episode_steps: int | None = None,
        seed: int | None = None,
    ) -> None:
        self.observation_space: spaces.Dict = check_goal_conditioned(model.observation_space)
        self.model = model
        self.action_space: spaces.Space = model.action_space
        self.value = self._make_value(model, value)
        if episode_steps is None:
            episode_steps = _time_limit(model) or DEFAULT_EPISODE_STEPS
        if not episode_steps >= 1:
            raise ValueError(f"episode_steps must be >= 1, got {episode_steps}")
        self.planner = self._make_planner(planner)
        self._rng = np.random.default_rng(seed)
        self.space = SubgoalSpace() if space is None else space
        self.space.bind(model, self.observation_space, self.planner.keeps_near_seen, self._seed())
        if isinstance(self.planner, GraphPlanner) and self.space.seen_states is None:
            self.planner = self._without_seen_states(planner)
        self.problem = PlanningProblem(self.value, self.space, int(episode_steps))
        self.follower = (
            self.planner.default_follower(self.problem) if follower is None else follower
        )
        if self.planner.needs_steps or self.follower.needs_steps:
            self.value.calibrate(self.space.seen_states)
        self.planner.bind(self.problem, self._rng)
        self.follower.bind(self.problem)
        if failures is True:
            failures = FailureMemory()
        self.failures: FailureMemory | None = failures or None
        self._envs: list[EpisodeState] = []
        #: the plans of each env's last finished episode
        self.last_episode_plans: list[list[Plan]] = []
        #: totals over every plan made so far
        self.stats = PlanStats()

    def _seed(self) -> int:
        return int(self._rng.integers(2**63))

    def _make_value(self, model: Any, value: ValueAdapter | ValueFunction | None) -> ValueAdapter:
        if isinstance(value, ValueAdapter):
            return value
        if callable(value):
            return FunctionValue(value, self.observation_space)
        if value is None:
            return make_value_adapter(model)
        raise TypeError(f"value must be a ValueAdapter or a callable, got {value!r}")

    def _make_planner(self, planner: str | Mapping[str, Any] | Planner) -> Planner:
        """The planner; a preset name that needs step counts falls back to the paper's CEM
        where the value has none."""
        made = make_planner(planner)
        if isinstance(planner, str) and made.needs_steps and self.value.steps_unavailable:
            warnings.warn(
                f"planner={planner!r} plans by the policy's step counts, which this value "
                f"cannot give ({self.value.steps_unavailable}): planning with "
                "planner='paper' (Eq. 3 over K segments of T steps) instead",
                stacklevel=3,
            )
            return PaperCEM()
        return made

    @staticmethod
    def _without_seen_states(planner: str | Mapping[str, Any] | Planner) -> Planner:
        """CEM over the steps for a graph preset where there are no seen states to build
        the graph from (a model loaded without its replay buffer)."""
        if isinstance(planner, Planner):
            return planner  # binding it raises, naming the fix
        warnings.warn(
            f"planner={planner!r} builds its graph from seen states and the model has no "
            "filled replay buffer: planning with planner='cem' instead (load the buffer with "
            "model.load_replay_buffer, or give SubgoalSpace(seen_states=...), for the graph)",
            stacklevel=3,
        )
        return StepCEM()

    @property
    def goal_dim(self) -> int:
        return self.problem.goal_dim

    @property
    def episode_plans(self) -> list[list[Plan]]:
        """The plans of each env's current (or, until its next one starts, last) episode."""
        return [env.plans for env in self._envs]

    def reset(self) -> None:
        """Forget every env's plan (the next ``predict`` plans afresh)."""
        self._envs = []
        self.last_episode_plans = []

    def _check_observation(self, observation: Any) -> tuple[dict[str, np.ndarray], bool]:
        """The observation as a batch of envs, and whether it was batched."""
        if not isinstance(observation, dict) or not set(GOAL_KEYS) <= set(observation):
            raise ValueError(f"the observation must be a dict with keys {GOAL_KEYS}")
        obs = {key: np.asarray(value) for key, value in observation.items()}
        goal_shape = (self.goal_dim,)
        batched = obs["desired_goal"].ndim == 2
        if not batched:
            obs = {key: value[None] for key, value in obs.items()}
        for key in ("desired_goal", "achieved_goal"):
            if obs[key].ndim != 2 or obs[key].shape[1:] != goal_shape:
                raise ValueError(
                    f"{key} must have shape {goal_shape} or (n_envs, {self.goal_dim}), got "
                    f"{np.shape(observation[key])}"
                )
        return obs, batched

    def replan(self, env: EpisodeState, observation: dict[str, np.ndarray], passed: bool) -> Plan:
        """Plan anew for one env, warm-started from the sub-goals still ahead (after the
        first where it was ``passed``: reached, or failed), and hand it to the follower."""
        warm = None if env.subgoals is None else env.subgoals[int(passed) :]
        plan = self.planner.plan(observation, warm, env.episode_step, env.failures)
        env.plans.append(plan)
        self.stats.record(plan)
        self.follower.begin(env, plan)
        return plan

    def _new_episode(self, i: int, goal: np.ndarray) -> EpisodeState:
        if self._envs[i].plans:
            self.last_episode_plans[i] = self._envs[i].plans
        failures = None if self.failures is None else self.failures.new_episode()
        self._envs[i] = EpisodeState(goal=goal.copy(), failures=failures)
        return self._envs[i]

    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Action of the low-level policy for the current sub-goal of each env, planning
        first where an episode starts (``episode_start``, or a new goal).

        An episode's plans move to :attr:`last_episode_plans` when it reaches
        ``episode_steps``, or when the next one starts.

        :return: the actions and ``state`` (unchanged: the planning state lives here)
        """
        obs, batched = self._check_observation(observation)
        n_envs = len(obs["desired_goal"])
        if len(self._envs) != n_envs:
            self._envs = [EpisodeState(goal=None) for _ in range(n_envs)]
            self.last_episode_plans = [[] for _ in range(n_envs)]
        starts = np.zeros(n_envs, bool) if episode_start is None else np.asarray(episode_start)
        targets = np.empty((n_envs, self.goal_dim))
        horizons = np.empty(n_envs, dtype=np.int64)
        for i, env in enumerate(self._envs):
            env_obs = {key: value[i] for key, value in obs.items()}
            new_goal = env.goal is None or not np.array_equal(env.goal, env_obs["desired_goal"])
            new_episode = bool(
                starts[i] or new_goal or env.episode_step >= self.problem.episode_steps
            )
            if new_episode:
                env = self._new_episode(i, env_obs["desired_goal"])
                self.replan(env, env_obs, passed=False)
            targets[i], horizons[i] = self.follower.step(
                env,
                env_obs,
                lambda passed, e=env, o=env_obs: self.replan(e, o, passed),
                new_episode,
            )
            env.episode_step += 1
            if env.episode_step == self.problem.episode_steps:
                self.last_episode_plans[i] = env.plans
        policy_obs = self.value.policy_observation(obs, targets, horizons)
        actions, _ = self.model.predict(policy_obs, deterministic=deterministic)
        return (actions if batched else actions[0]), state
