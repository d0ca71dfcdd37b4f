"""Temporal difference models (Pong et al., 2018) as a TD3 variant, paper Section 2.1."""

from __future__ import annotations

from numbers import Integral
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import obs_as_tensor

from sb3_ptp.common.fast_ops import adam_step, polyak_update_, step_is_wrapped
from sb3_ptp.common.goal_env import check_goal_env, vector_reward_dim
from sb3_ptp.common.validation import is_whole_number
from sb3_ptp.tdm.buffers import TDMReplayBuffer, check_relabel_ratios
from sb3_ptp.tdm.policies import TAU_KEY, MultiInputPolicy, TDMPolicy, check_tau

SelfTDM = TypeVar("SelfTDM", bound="TDM")


def _flushes_denormals() -> bool:
    """Whether torch flushes denormal floats to zero now (torch has no getter: a denormal
    float32 made by a multiplication is zero exactly when flushing is on)."""
    tiny = th.tensor([1e-30], dtype=th.float32) * th.tensor([1e-10], dtype=th.float32)
    return bool(tiny.item() == 0.0)


class TDM(TD3):
    """Temporal difference model trained with TD3 (finite-horizon, goal- and tau-conditioned).

    ``Q(s, a, g, tau)`` predicts (minus) how far from goal ``g`` the policy ends after
    ``tau`` more steps. Targets (discount 1, TD3's twin critics, target noise and delayed
    policy updates): ``y = r + (1 - 1[tau = 0]) min_k Q_k'(s', pi'(s', g, tau - 1), g, tau - 1)``
    with ``r = -1[tau = 0] d(s', g)`` (paper Eq. 2). Goals and tau are relabelled for every
    sampled transition by :class:`~sb3_ptp.tdm.buffers.TDMReplayBuffer`.

    The remaining horizon reaches the policy as a ``"tau"`` entry of the Dict observation:
    ``predict(obs, tau=...)`` adds it (or pass a dict that already has it); without either,
    ``predict`` uses ``default_tau``, so SB3's ``evaluate_policy`` and ``EvalCallback`` work
    on a bare TDM. During ``learn`` it counts down from ``max_tau`` by one per step and
    restarts at ``max_tau`` after 0 and at every episode start.

    ``TDM.load(path)`` without an env loads for inference (``predict``, ``value``); learning
    needs an env (``TDM.load(path, env=...)`` or ``set_env``).

    :param policy: ``"MultiInputPolicy"`` (:class:`~sb3_ptp.tdm.policies.TDMPolicy`)
    :param env: a goal env (Dict observation with observation / achieved_goal /
        desired_goal and a batched ``compute_reward``)
    :param max_tau: largest remaining horizon (>= 1)
    :param default_tau: the remaining horizon ``predict`` uses when given none (None:
        ``max_tau``). For MF TDM that is the policy told, at every step, that the goal is
        ``max_tau`` steps away: the long-horizon mode capped at ``max_tau``
    :param vectorized: one Q output per goal dimension (vectorized TDM) or a scalar
    :param relabel_ratios: probabilities of the ``rollout``, ``env``, ``buffer`` and
        ``future`` goal strategies (default 0.2 / 0.2 / 0.2 / 0.4)
    :param reward_scale: factor on the TDM reward
    :param exploration_noise: std of the Gaussian action noise used when ``action_noise``
        is None (0 disables it)
    :param n_threads: torch intra-op threads used during ``learn`` (restored afterwards;
        None, the default, leaves torch's setting, as SB3's algorithms do). Where several
        trainings share the cores, 1 is faster: extra threads then wait for a busy core.
    :param flush_denormal: flush denormal floats to zero during ``learn`` (the setting
        found before ``learn`` is restored afterwards). Adam's moment estimates of
        parameters whose gradient is zero (dead ReLUs) decay into the denormal range,
        where CPU arithmetic is many times slower; flushing values below 1e-38 to zero
        does not change what is learnt.
    :param learning_rate: learning rate, or SB3's schedule (a function of the progress
        remaining), set before every update; an optimizer that a torch LR scheduler
        drives (``torch.optim.lr_scheduler`` on ``model.actor.optimizer`` or
        ``model.critic.optimizer``) keeps the scheduler's rate instead
    :param buffer_size: replay buffer size in transitions (SB3 splits it over the envs)
    :param learning_starts: random-action steps before learning (updates also wait for
        the first complete episode, so any value works with any number of envs)
    :param batch_size: minibatch size
    :param tau: Polyak coefficient of the target networks (TD3's ``tau``, not the horizon)
    :param gamma: discount (1 for TDM)
    :param train_freq: update every ``train_freq`` steps
    :param gradient_steps: gradient steps per update (-1: as many as env steps collected)
    :param action_noise: exploration noise (overrides ``exploration_noise``)
    :param policy_delay: critic updates per actor update
    :param target_policy_noise: std of the target policy smoothing noise
    :param target_noise_clip: clip of that noise
    :param copy_info_dict: store info dicts for ``compute_reward``
    :param stats_window_size: episodes averaged in the rollout logs
    :param tensorboard_log: TensorBoard log folder
    :param policy_kwargs: extra policy arguments (e.g. ``net_arch``)
    :param verbose: verbosity level
    :param seed: random seed
    :param device: torch device
    :param _init_setup_model: build the networks now
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MultiInputPolicy": MultiInputPolicy}
    policy: TDMPolicy
    replay_buffer: TDMReplayBuffer

    def __init__(
        self,
        policy: str | type[TDMPolicy],
        env: GymEnv | str,
        max_tau: int = 25,
        default_tau: int | None = None,
        vectorized: bool = True,
        relabel_ratios: dict[str, float] | None = None,
        reward_scale: float = 1.0,
        exploration_noise: float = 0.1,
        n_threads: int | None = None,
        flush_denormal: bool = True,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1000,
        batch_size: int = 128,
        tau: float = 0.005,
        gamma: float = 1.0,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = -1,
        action_noise: ActionNoise | None = None,
        policy_delay: int = 2,
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        copy_info_dict: bool = False,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "cpu",
        _init_setup_model: bool = True,
    ) -> None:
        if not (is_whole_number(max_tau) and max_tau >= 1):
            raise ValueError(f"max_tau must be an integer >= 1, got {max_tau!r}.")
        if default_tau is not None and not (
            is_whole_number(default_tau) and 0 <= default_tau <= max_tau
        ):
            raise ValueError(
                f"default_tau must be an integer in [0, max_tau={max_tau}], got {default_tau!r}."
            )
        if relabel_ratios is not None:
            check_relabel_ratios(relabel_ratios)
        if n_threads is not None and not (isinstance(n_threads, Integral) and n_threads >= 1):
            raise ValueError(f"n_threads must be an integer >= 1 or None, got {n_threads!r}.")
        self.max_tau = int(max_tau)
        self.default_tau = None if default_tau is None else int(default_tau)
        self.vectorized = vectorized
        self.n_threads = n_threads
        self.flush_denormal = flush_denormal
        policy_kwargs = dict(policy_kwargs or {})
        policy_kwargs.update(max_tau=self.max_tau, vectorized=vectorized)
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=TDMReplayBuffer,
            replay_buffer_kwargs=dict(
                max_tau=self.max_tau,
                vectorized=vectorized,
                relabel_ratios=relabel_ratios,
                reward_scale=reward_scale,
                copy_info_dict=copy_info_dict,
            ),
            policy_delay=policy_delay,
            target_policy_noise=target_policy_noise,
            target_noise_clip=target_noise_clip,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        if self.env is not None:
            check_goal_env(self.env)
            if vectorized:
                self.policy_kwargs["reward_dim"] = vector_reward_dim(self.env)
            if action_noise is None and exploration_noise > 0:
                assert isinstance(self.action_space, spaces.Box)
                n_actions = self.action_space.shape[0]
                self.action_noise = NormalActionNoise(
                    np.zeros(n_actions), exploration_noise * np.ones(n_actions)
                )
        self._rollout_tau: np.ndarray | None = None
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        if self.env is None and self.replay_buffer is None:
            # Loaded without an env (inference): the buffer gets the env in set_env.
            self.replay_buffer = TDMReplayBuffer(
                self.buffer_size,
                self.observation_space,  # type: ignore[arg-type]
                self.action_space,
                env=None,  # type: ignore[arg-type]
                device=self.device,
                n_envs=self.n_envs,
                **self.replay_buffer_kwargs,
            )
        super()._setup_model()
        self._actor_params = list(self.actor.parameters())
        self._actor_target_params = list(self.actor_target.parameters())
        self._critic_params = list(self.critic.parameters())
        self._critic_target_params = list(self.critic_target.parameters())

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """Set the env (SB3's ``set_env``), check that it is a goal env and give it to the
        replay buffer if the model was loaded without one."""
        super().set_env(env, force_reset=force_reset)
        assert self.env is not None
        check_goal_env(self.env)
        if self.replay_buffer is not None and self.replay_buffer.env is None:
            self.replay_buffer.set_env(self.env)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        env_reset = reset_num_timesteps or self._last_obs is None
        result = super()._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        if env_reset or self._rollout_tau is None:
            assert self.env is not None
            self._rollout_tau = np.full(self.env.num_envs, self.max_tau, dtype=np.int64)
        return result

    def _sample_action(
        self,
        learning_starts: int,
        action_noise: ActionNoise | None = None,
        n_envs: int = 1,
    ) -> tuple[np.ndarray, np.ndarray]:
        """TD3's exploration (random warm-up, then the policy plus noise), the policy seeing
        the rollout's remaining horizon; it is called on the batch directly, skipping the
        input checks of ``predict``."""
        assert isinstance(self._last_obs, dict) and self._rollout_tau is not None
        if self.num_timesteps < learning_starts:
            samples = [self.action_space.sample() for _ in range(n_envs)]
            scaled_action = self.policy.scale_action(np.array(samples))
        else:
            obs = {key: self._last_obs[key] for key in ("observation", "desired_goal")}
            obs[TAU_KEY] = self._rollout_tau.astype(np.float32)[:, None]
            with th.no_grad():
                scaled_action = self.actor(obs_as_tensor(obs, self.device)).cpu().numpy()
        if action_noise is not None:
            scaled_action = np.clip(scaled_action + action_noise(), -1, 1)
        return self.policy.unscale_action(scaled_action), scaled_action

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store the transition, then count tau down (restart after 0 and at episode ends)."""
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        assert self._rollout_tau is not None
        self._rollout_tau -= 1
        self._rollout_tau[(self._rollout_tau < 0) | dones.astype(bool)] = self.max_tau

    def predict(  # type: ignore[override]
        self,
        observation: dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        tau: np.ndarray | float | int | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Action of ``pi(s, g, tau)`` for one or a batch of Dict observations.

        :param observation: the goal env's Dict observation; may carry a ``"tau"`` entry
        :param tau: remaining horizon: a scalar or one per observation (default: the
            observation's ``"tau"`` entry, else ``default_tau``)
        :return: the action(s) and the (unused) state
        """
        if not isinstance(observation, dict):
            raise TypeError("TDM.predict takes the goal env's Dict observation.")
        if TAU_KEY in observation and tau is not None:
            raise ValueError("Give tau either as tau=... or as the 'tau' entry, not both.")
        horizon = observation.get(TAU_KEY) if tau is None else tau
        if horizon is not None:
            check_tau(np.asarray(horizon, dtype=np.float64), self.max_tau)
        if TAU_KEY not in observation:
            if tau is None:
                tau = self.max_tau if self.default_tau is None else self.default_tau
            obs_shape = self.observation_space["observation"].shape  # type: ignore[index]
            batched = np.shape(observation["observation"]) != obs_shape
            n = len(observation["observation"]) if batched else 1
            if np.size(tau) not in (1, n):
                raise ValueError(
                    f"tau has {np.size(tau)} values for {n} observations: give one, or one each."
                )
            tau_column = np.broadcast_to(np.asarray(tau, dtype=np.float32).reshape(-1, 1), (n, 1))
            observation = {**observation, TAU_KEY: tau_column if batched else tau_column[0]}
        return self.policy.predict(observation, state, episode_start, deterministic)

    def value(
        self,
        obs: th.Tensor,
        goal: th.Tensor,
        tau: th.Tensor | float | int,
        reduction: str = "sum",
    ) -> th.Tensor:
        """``V(s, g, tau)`` for a batch of torch tensors, without gradients.

        See :meth:`~sb3_ptp.tdm.policies.TDMPolicy.value`.
        """
        return self.policy.value(obs, goal, tau, reduction)

    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        """TD3 updates on relabelled TDM minibatches (fused twin critics, vector targets;
        explicit gradients or autograd, see :class:`~sb3_ptp.tdm.policies.TDMPolicy`).

        Relabelling draws from complete episodes only: until the first one ends (several
        envs and a short warm-up), the updates wait instead of failing.
        """
        if not self.replay_buffer.has_complete_episode():
            return
        self.policy.set_training_mode(True)
        # SB3's schedule sets the learning rates, except where a torch LR scheduler does
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        self._update_learning_rate([opt for opt in optimizers if not step_is_wrapped(opt)])
        actor_losses, critic_losses = [], []
        # No data arrives between these updates, so their minibatches are drawn (and
        # relabelled) in one call: the same distribution as one draw per update.
        batches = self.replay_buffer.sample(
            batch_size * gradient_steps, env=self._vec_normalize_env
        ).split(batch_size)
        for data in batches:
            self._n_updates += 1
            with th.no_grad():
                noise = th.randn_like(data.actions).mul_(self.target_policy_noise)
                noise.clamp_(-self.target_noise_clip, self.target_noise_clip)
                next_q = self.policy.target_q_values(data.next_observations, noise)
                target_q = data.rewards + (1.0 - data.dones) * self.gamma * next_q
            obs = data.observations
            critic_losses.append(self.policy.critic_gradients(obs, data.actions, target_q))
            adam_step(self.critic.optimizer)

            if self._n_updates % self.policy_delay == 0:
                actor_losses.append(self.policy.actor_gradients(obs))
                adam_step(self.actor.optimizer)
                polyak_update_(self._critic_target_params, self._critic_params, self.tau)
                polyak_update_(self._actor_target_params, self._actor_params, self.tau)

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:  # plain Python means: np.mean costs 8 us a call on these lists
            self.logger.record("train/actor_loss", sum(actor_losses) / len(actor_losses))
        self.logger.record("train/critic_loss", sum(critic_losses) / len(critic_losses))

    def learn(
        self: SelfTDM,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "TDM",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfTDM:
        if self.env is None:
            raise ValueError(
                "TDM needs an env to learn: it was loaded without one (for inference); "
                "pass env= to TDM.load or call set_env(env)"
            )
        threads = th.get_num_threads()
        flushing = _flushes_denormals()
        if self.n_threads is not None:
            th.set_num_threads(self.n_threads)
        if self.flush_denormal:
            th.set_flush_denormal(True)
        try:
            return super().learn(
                total_timesteps=total_timesteps,
                callback=callback,
                log_interval=log_interval,
                tb_log_name=tb_log_name,
                reset_num_timesteps=reset_num_timesteps,
                progress_bar=progress_bar,
            )
        finally:
            th.set_num_threads(threads)
            th.set_flush_denormal(flushing)

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "_actor_params",
            "_actor_target_params",
            "_critic_params",
            "_critic_target_params",
            "_rollout_tau",
        ]
