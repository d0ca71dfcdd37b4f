"""Image goal envs as latent goal envs: what TDM, SB3's HER algorithms and the
PlanningWrapper train and plan on in the image experiments (paper Section 4).

The observation, achieved goal and desired goal become the VAE's encoder means
(float32 boxes of ``latent_dim``); replay buffers store those latents, never images.
Rewards, by ``reward``:

- ``"latent"``: paper Eq. 4, minus the distance between latents (``compute_reward``);
  vectorized TDM takes the per-dimension distances of the latents themselves;
- ``"flow"``: minus the distance between the latents' points in the base space of a flow
  fit on the latents (:class:`~sb3_ptp.planning.density.SubgoalDensity`; issue 50's test
  of whether that space measures distance better than the latents do, docs/vae.md);
  ``vector_reward`` gives the per-dimension base-space distances for vectorized TDM;
- ``"state"``: paper Eq. 2, the env's own reward of the true states behind the two
  latents. Every latent the wrapper hands out is remembered with the true state of its
  image (read from the state stamp, :class:`LatentStates`), so goals a replay buffer
  relabels get the true-state reward (to within what the image can show: see
  :class:`LatentStates`); ``vector_reward`` gives the per-dimension state distances for
  vectorized TDM.

The stamp lives in the images' lowest bits: the encoder clears them
(:func:`~sb3_ptp.vae.model.images_to_tensor`), so no true state reaches the policy.
:class:`LatentGoalWrapper` wraps one env (Gymnasium's and SB3's env checkers accept it;
several in one ``DummyVecEnv`` share a :class:`LatentStates`); :class:`VecLatentGoalWrapper`
wraps a VecEnv and encodes the images of all its envs in one batch.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from sb3_ptp.common.row_cache import rows_once
from sb3_ptp.common.validation import is_whole_number
from sb3_ptp.planning.density import SubgoalDensity
from sb3_ptp.vae.model import ConvVAE

REWARDS = ("state", "latent", "flow")
#: goals rendered and encoded once for relabelling (:class:`LatentGoals`)
GOAL_POOL_SIZE = 2000


class LatentStates:
    """The true state behind every latent handed out, keyed by the float32 bytes that a
    replay buffer stores and returns unchanged.

    Exact wherever one state made the image. States that the renderer draws identically
    (on the pointmass: 11.6% of a 2000-step random walk, at most 0.052 apart, about a
    third of a pixel; ``benchmarks/image_aliasing.py``) give identical images, hence one
    latent; it keeps the state first seen with it, so its reward never changes during
    training.
    """

    def __init__(self) -> None:
        self._states: dict[bytes, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self._states)

    def add(self, latents: np.ndarray, states: np.ndarray) -> None:
        for latent, state in zip(np.asarray(latents, np.float32), states, strict=True):
            self._states.setdefault(latent.tobytes(), np.array(state))

    def lookup(self, latents: np.ndarray) -> np.ndarray:
        """States ``(*batch, state_dim)`` of latents ``(*batch, latent_dim)``.

        :raises KeyError: for a latent this wrapper never produced
        """
        latents = np.asarray(latents, np.float32)
        flat = latents.reshape(-1, latents.shape[-1])
        try:
            states = np.stack([self._states[latent.tobytes()] for latent in flat])
        except KeyError:
            raise KeyError(
                "a latent goal that no image of this wrapper produced: the true-state reward "
                "needs latents from the wrapper's own observations or sample_goals"
            ) from None
        return states.reshape(*latents.shape[:-1], states.shape[-1])

    def save(self, path: str | Path, latents: np.ndarray) -> None:
        """Save the true states of ``latents`` (a replay buffer's: :func:`buffer_latents`)
        to the ``.npz`` file ``path``: a wrapper made anew (a resumed run) must know them,
        or the true-state reward of a relabelled old goal fails.

        :raises KeyError: for a latent this table does not hold
        """
        latents = np.asarray(latents, np.float32)
        np.savez(path, latents=latents, states=self.lookup(latents))

    def load(self, path: str | Path) -> None:
        """Add the latents and states that :meth:`save` wrote to ``path``."""
        with np.load(path) as saved:
            self.add(saved["latents"], saved["states"])


def buffer_latents(buffer: DictReplayBuffer) -> np.ndarray:
    """The distinct latents a dict replay buffer holds (every key of its observations and
    next observations)."""
    stored = buffer.buffer_size if buffer.full else buffer.pos
    arrays = [
        observations[key][:stored]
        for observations in (buffer.observations, buffer.next_observations)
        for key in observations
    ]
    return np.unique(np.concatenate([a.reshape(-1, a.shape[-1]) for a in arrays]), axis=0)


def latent_goal_space(latent_dim: int) -> spaces.Dict:
    box = spaces.Box(-np.inf, np.inf, (latent_dim,), np.float32)
    return spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})


def _check_density(density: SubgoalDensity | None, reward: str, latent_dim: int) -> None:
    """A flow reward needs a fitted density of latents of the VAE's size; no other reward
    takes one."""
    if reward != "flow":
        if density is not None:
            raise ValueError(f"a density is the flow reward's: reward={reward!r} takes none")
        return
    if density is None or not density.fitted:
        raise ValueError(
            "reward='flow' needs a SubgoalDensity fitted on the VAE's latents: "
            "density = SubgoalDensity(); density.fit(vae.embed(images))"
        )
    if density.dim != latent_dim:
        raise ValueError(
            f"the density models points of {density.dim} dimensions, the VAE's latents have "
            f"{latent_dim}: fit it on this VAE's latents"
        )


def _check_image_env(space: spaces.Space, vae: ConvVAE) -> None:
    size = vae.config.image_size
    image = getattr(space, "spaces", {}).get("observation")
    if not (isinstance(image, spaces.Box) and image.dtype == np.uint8 and len(image.shape) == 3):
        raise ValueError(
            f"the latent goal wrapper needs an image goal env (uint8 image observations), "
            f"got observation space {space}"
        )
    if image.shape != (size, size, 3):
        raise ValueError(f"the env's images are {image.shape}, the VAE takes ({size}, {size}, 3)")


class LatentGoals:
    """What both wrappers share: encoding, the state table and the rewards.

    :param vae: the trained VAE
    :param task: the unwrapped image env (its ``goal_positions`` reads the stamped state
        of images, its ``state_reward`` rewards true states)
    :param reward: ``"state"`` (Eq. 2), ``"latent"`` (Eq. 4) or ``"flow"`` (the base space
        of ``density``)
    :param states: the table to fill (share one among envs of one process)
    :param goal_pool_size: goals of the env's distribution rendered and encoded once, on
        the first ``sample_goals``, which then draws from them (as the authors' presampled
        goals): a relabelled minibatch would otherwise render and encode a goal image per
        relabelled row, several times an env step's cost
    :param density: for ``reward="flow"``, a density fitted on latents of this VAE
    """

    def __init__(
        self,
        vae: ConvVAE,
        task: gym.Env,
        reward: str,
        states: LatentStates | None = None,
        goal_pool_size: int = GOAL_POOL_SIZE,
        density: SubgoalDensity | None = None,
    ) -> None:
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        if reward == "state" and not hasattr(task, "state_reward"):
            raise ValueError(f"{type(task).__name__} has no state_reward: use reward='latent'")
        _check_density(density, reward, vae.config.latent_dim)
        self.density = density
        #: each latent's base point, computed once (a relabelled goal is a latent seen before)
        self._base_points: dict[bytes, np.ndarray] = {}
        self.vae = vae
        self.task = task
        self.reward = reward
        self.states = states if states is not None else LatentStates()
        self.latent_dim = vae.config.latent_dim
        self.state_dim = int(
            np.shape(task.goal_positions(task.observation_space["desired_goal"].sample()[None]))[-1]
        )
        #: per-dimension rewards for vectorized TDM: the state's or the base space's
        #: dimensions, or None (latent reward: TDM takes the latents' own dimensions)
        self.vector_reward_dim = {"state": self.state_dim, "flow": self.latent_dim}.get(reward)
        if not (is_whole_number(goal_pool_size) and goal_pool_size >= 1):
            raise ValueError(f"goal_pool_size must be an integer >= 1, got {goal_pool_size}")
        self.goal_pool_size = int(goal_pool_size)
        self._goal_pool: np.ndarray | None = None

    def encode(self, images: np.ndarray) -> np.ndarray:
        """Latents of a batch of images, remembered with their stamped true states."""
        latents = self.vae.embed(images)
        if self.reward == "state":
            self.states.add(latents, self.task.goal_positions(images))
        return latents

    def base_points(self, latents: np.ndarray) -> np.ndarray:
        """The flow's base points ``(*batch, latent_dim)`` of ``latents``, each computed once."""
        assert self.density is not None, "base points are the flow reward's"
        latents = np.asarray(latents, np.float32)
        flat = latents.reshape(-1, latents.shape[-1])
        points = rows_once(self._base_points, flat, self.density.to_base)
        return points.reshape(latents.shape)

    def compute_reward(self, achieved: np.ndarray, desired: np.ndarray, info: Any) -> np.ndarray:
        if self.reward == "latent":
            return -np.linalg.norm(np.asarray(achieved) - np.asarray(desired), axis=-1)
        if self.reward == "flow":
            apart = self.base_points(achieved) - self.base_points(desired)
            return -np.linalg.norm(apart, axis=-1)
        return self.task.state_reward(self.states.lookup(achieved), self.states.lookup(desired))

    def vector_reward(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """Per-dimension rewards for vectorized TDM: the true states' ``-|s_a - s_d|``
        (Eq. 2), or the base points' ``-|b_a - b_d|`` (the flow reward)."""
        if self.reward == "flow":
            return -np.abs(self.base_points(achieved) - self.base_points(desired))
        if self.reward != "state":
            raise ValueError(
                "vector_reward is the true-state or the flow reward: use reward='state' or 'flow'"
            )
        return -np.abs(self.states.lookup(achieved) - self.states.lookup(desired))

    def sample_goals(self, n: int) -> np.ndarray:
        """Latents of ``n`` goal images of the env's goal distribution, drawn (with
        replacement, from numpy's global generator, which SB3 seeds) from the pool."""
        if self._goal_pool is None:
            self._goal_pool = self.encode(np.asarray(self.task.sample_goals(self.goal_pool_size)))
        return self._goal_pool[np.random.randint(len(self._goal_pool), size=n)]


class LatentGoalWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """One image goal env as a latent goal env (see the module docstring).

    The goal image is encoded once per episode, the observation image once per step
    (it is also the achieved goal).

    :param env: a ``ptp/...-Image`` env
    :param vae: the trained VAE (its image size must match the env's)
    :param reward: ``"state"`` (Eq. 2), ``"latent"`` (Eq. 4) or ``"flow"``
    :param states: the latent-to-state table, to share among the envs of a ``DummyVecEnv``
    :param goal_pool_size: goals encoded once for ``sample_goals`` (:class:`LatentGoals`)
    :param density: the flow of ``reward="flow"``, fitted on this VAE's latents
    """

    def __init__(
        self,
        env: gym.Env,
        vae: ConvVAE,
        reward: str = "state",
        states: LatentStates | None = None,
        goal_pool_size: int = GOAL_POOL_SIZE,
        density: SubgoalDensity | None = None,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            vae=vae,
            reward=reward,
            states=states,
            goal_pool_size=goal_pool_size,
            density=density,
        )
        gym.Wrapper.__init__(self, env)
        _check_image_env(env.observation_space, vae)
        self.goals = LatentGoals(vae, env.unwrapped, reward, states, goal_pool_size, density)
        self.observation_space = latent_goal_space(vae.config.latent_dim)
        self.vector_reward_dim = self.goals.vector_reward_dim
        self._goal_latent: np.ndarray | None = None

    def _latent_observation(
        self, obs: dict[str, np.ndarray], new_goal: bool
    ) -> dict[str, np.ndarray]:
        images = [obs["observation"]] + ([obs["desired_goal"]] if new_goal else [])
        latents = self.goals.encode(np.stack(images))
        if new_goal:
            self._goal_latent = latents[1]
        assert self._goal_latent is not None
        return {
            "observation": latents[0],
            "achieved_goal": latents[0].copy(),
            "desired_goal": self._goal_latent.copy(),
        }

    def reset(self, **kwargs: Any) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        return self._latent_observation(obs, new_goal=True), info

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        latent = self._latent_observation(obs, new_goal=False)
        if self.goals.reward != "state":  # rewards of the latents, not the env's
            reward = float(
                self.goals.compute_reward(latent["achieved_goal"], latent["desired_goal"], info)
            )
        return latent, reward, terminated, truncated, info

    def compute_reward(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any
    ) -> np.ndarray:
        """The wrapper's reward for any batch of latent goals (what HER relabels with)."""
        return self.goals.compute_reward(achieved_goal, desired_goal, info)

    def vector_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        return self.goals.vector_reward(achieved_goal, desired_goal)

    def sample_goals(self, n: int) -> np.ndarray:
        return self.goals.sample_goals(n)


class VecLatentGoalWrapper(VecEnvWrapper):
    """A VecEnv of image goal envs as latent goal envs, encoding the images of all envs in
    one batch per step. Replay buffers that call ``env_method("compute_reward", ...)``,
    ``"vector_reward"`` or ``"sample_goals"`` get the latent versions.

    :param venv: a VecEnv of ``ptp/...-Image`` envs (not image-transposed)
    :param vae: the trained VAE
    :param reward: ``"state"`` (Eq. 2), ``"latent"`` (Eq. 4) or ``"flow"``
    :param goal_pool_size: goals encoded once for ``sample_goals`` (:class:`LatentGoals`)
    :param density: the flow of ``reward="flow"``, fitted on this VAE's latents
    """

    HANDLED = ("compute_reward", "vector_reward", "sample_goals")

    def __init__(
        self,
        venv: VecEnv,
        vae: ConvVAE,
        reward: str = "state",
        goal_pool_size: int = GOAL_POOL_SIZE,
        density: SubgoalDensity | None = None,
    ) -> None:
        _check_image_env(venv.observation_space, vae)
        task = _LocalTask(venv)
        super().__init__(venv, observation_space=latent_goal_space(vae.config.latent_dim))
        self.goals = LatentGoals(
            vae,
            task,  # type: ignore[arg-type]
            reward,
            goal_pool_size=goal_pool_size,
            density=density,
        )
        self.vector_reward_dim = self.goals.vector_reward_dim
        self._goal_latents = np.zeros((venv.num_envs, vae.config.latent_dim), np.float32)

    def _latent_observations(
        self, obs: dict[str, np.ndarray], new_goals: np.ndarray, terminal_images: list[np.ndarray]
    ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The latent observations of ``obs`` (goal images encoded only for the envs of
        ``new_goals``), and the latents of ``terminal_images``: one encoder batch."""
        n, n_goals = self.num_envs, int(new_goals.sum())
        parts = [obs["observation"], obs["desired_goal"][new_goals]]
        images = np.concatenate(parts + [image[None] for image in terminal_images])
        latents = self.goals.encode(images)
        self._goal_latents[new_goals] = latents[n : n + n_goals]
        observations = {
            "observation": latents[:n],
            "achieved_goal": latents[:n].copy(),
            "desired_goal": self._goal_latents.copy(),
        }
        return observations, latents[n + n_goals :]

    def reset(self) -> dict[str, np.ndarray]:
        obs = self.venv.reset()
        return self._latent_observations(obs, np.ones(self.num_envs, dtype=bool), [])[0]  # type: ignore[arg-type]

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        finished_goals = self._goal_latents.copy()  # the goals of the episodes that ended
        ended = [
            index
            for index, done in enumerate(dones)
            if done and infos[index].get("terminal_observation") is not None
        ]
        # an env that finished was reset: its observation holds the next episode's goal
        latent, terminal_latents = self._latent_observations(
            obs,  # type: ignore[arg-type]
            np.asarray(dones, dtype=bool),
            [infos[index]["terminal_observation"]["observation"] for index in ended],
        )
        for index, terminal_latent in zip(ended, terminal_latents):
            infos[index]["terminal_observation"] = {
                "observation": terminal_latent,
                "achieved_goal": terminal_latent.copy(),
                "desired_goal": finished_goals[index].copy(),
            }
        if self.goals.reward != "state":  # rewards of the latents, not the env's
            rewards = self.goals.compute_reward(
                latent["achieved_goal"], latent["desired_goal"], infos
            )
            for index, done in enumerate(dones):
                final = infos[index].get("terminal_observation")
                if done and final is not None:
                    rewards[index] = self.goals.compute_reward(
                        final["achieved_goal"], final["desired_goal"], None
                    )
        return latent, rewards, dones, infos

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        if attr_name == "vector_reward_dim":
            value = self.vector_reward_dim
        elif attr_name in self.HANDLED:
            value = getattr(self.goals, attr_name)
        else:
            return self.venv.get_attr(attr_name, indices)
        return [value] * len(self._get_indices(indices))

    def has_attr(self, attr_name: str) -> bool:
        return attr_name in (*self.HANDLED, "vector_reward_dim") or self.venv.has_attr(attr_name)

    def env_method(
        self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any
    ) -> list[Any]:
        if method_name in self.HANDLED:
            method = getattr(self.goals, method_name)
            return [method(*args, **kwargs) for _ in self._get_indices(indices)]
        return self.venv.env_method(method_name, *args, indices=indices, **kwargs)

    def _get_indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)


class _LocalTask:
    """The parts of the VecEnv's first env that :class:`LatentGoals` needs, called
    through the VecEnv (so it works with subprocesses too)."""

    def __init__(self, venv: VecEnv) -> None:
        self.venv = venv
        self.observation_space = venv.observation_space

    def goal_positions(self, images: np.ndarray) -> np.ndarray:
        return self.venv.env_method("goal_positions", images, indices=[0])[0]

    def state_reward(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        return self.venv.env_method("state_reward", achieved, desired, indices=[0])[0]

    def sample_goals(self, n: int) -> np.ndarray:
        return self.venv.env_method("sample_goals", n, indices=[0])[0]


def _state_table(env: VecEnv) -> LatentStates | None:
    """The latent-to-state table behind ``env`` when its rewards need one (a
    :class:`VecLatentGoalWrapper` with the true-state reward), else None."""
    if isinstance(env, VecLatentGoalWrapper) and env.goals.reward == "state":
        return env.goals.states
    return None


def save_buffer_states(env: VecEnv, buffer: DictReplayBuffer, path: str | Path) -> bool:
    """Save the true states of ``buffer``'s latents beside a saved replay buffer, where
    ``env`` rewards by true states (nothing to save otherwise); returns whether it did.
    :func:`load_buffer_states` gives them to the env of a resumed run."""
    table = _state_table(env)
    if table is None:
        return False
    table.save(path, buffer_latents(buffer))
    return True


def load_buffer_states(env: VecEnv, path: str | Path) -> bool:
    """Teach ``env`` the states :func:`save_buffer_states` saved, where it needs them;
    returns whether it did.

    :raises FileNotFoundError: if ``env`` needs them and ``path`` does not exist
    """
    table = _state_table(env)
    if table is None:
        return False
    if not Path(path).exists():
        raise FileNotFoundError(
            f"{path}: the true states of the saved replay buffer's latents are missing; "
            "without them the true-state reward of relabelled goals cannot be computed"
        )
    table.load(path)
    return True
