"""Image experiments: the experiment's one VAE and the latent envs of its runs.

The VAE lives in ``<root>/<experiment>/vae/`` (on the storage every run sees): trained
there once, before any run, from the ``vae:`` training spec, or copied there from the
saved VAE at ``vae: path``. ``source.json``, written last, records where it came from, so
a later start reuses it and never retrains it. Runs record the VAE's config and a hash of
its weights in their fingerprints, so no run resumes with another VAE.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from sb3_ptp.experiments.checkpoints import write_json
from sb3_ptp.experiments.config import ConfigError, Experiment, RunSpec, VAESpec
from sb3_ptp.vae import ConvVAE, VAEConfig, collect_dataset, train_vae
from sb3_ptp.vae.wrapper import VecLatentGoalWrapper

#: The record of the saved VAE's origin, written after the VAE itself.
SOURCE_FILE = "source.json"
#: Seed of the VAE's data and of its training.
VAE_SEED = 0


def weights_sha256(vae: ConvVAE) -> str:
    """SHA-256 of the VAE's state dict (names and tensor bytes), whatever file holds it."""
    digest = hashlib.sha256()
    for name, tensor in sorted(vae.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def _load(path: Path, what: str) -> ConvVAE:
    try:
        return ConvVAE.load(path)
    except ValueError as error:
        raise ConfigError(f"{what}: {error}") from error


def _config(env: gym.Env, train: dict[str, Any]) -> VAEConfig:
    """The config of the VAE that ``train`` trains on ``env``'s images and actions."""
    return VAEConfig(
        image_size=env.observation_space["observation"].shape[0],  # type: ignore[index]
        latent_dim=train["latent_dim"],
        beta=train["beta"],
        action_dim=int(np.prod(env.action_space.shape)),  # type: ignore[arg-type]
        dynamics_weight=train["dynamics_weight"],
    )


def _train(experiment: Experiment, train: dict[str, Any], folder: Path) -> ConvVAE:
    """A VAE trained on ``train["samples"]`` fresh image triples of the experiment's env."""
    env = gym.make(experiment.envs[0])
    dataset = collect_dataset(env, train["samples"], seed=VAE_SEED)
    th.manual_seed(VAE_SEED)  # the initial weights too: the same spec trains the same VAE
    vae = ConvVAE(_config(env, train))
    env.close()
    train_vae(
        vae, dataset, epochs=train["epochs"], tensorboard_log=folder / "tensorboard", seed=VAE_SEED
    )
    return vae


def _check_fits(vae: ConvVAE, env_id: str) -> None:
    """:raises ConfigError: if the VAE takes images of another size than the env's"""
    env = gym.make(env_id)
    shape = env.observation_space["observation"].shape  # type: ignore[index]
    env.close()
    size = vae.config.image_size
    if shape != (size, size, 3):
        raise ConfigError(f"{env_id} shows {shape} images, the VAE takes ({size}, {size}, 3)")


def _record(spec: VAESpec, vae: ConvVAE) -> dict[str, Any]:
    """The VAE as the runs record it (``RunSpec.vae``)."""
    config = json.loads(json.dumps(asdict(vae.config)))  # tuples as lists, as in JSON
    return {"reward": spec.reward, "config": config, "weights_sha256": weights_sha256(vae)}


def pending_vae(experiment: Experiment, root: str | Path) -> tuple[ConvVAE, dict] | None:
    """The experiment's VAE before :func:`experiment_vae` puts it in ``<root>``, with its
    record (``RunSpec.vae``), for checking the grid before anything is copied or trained:
    the saved VAE of ``vae: path``, or an untrained VAE of the config that ``vae: train``
    will train (the training takes minutes to an hour). None without a ``vae:`` section,
    or once the VAE is there."""
    spec = experiment.vae
    folder = Path(root).resolve() / experiment.name / "vae"
    if spec is None or (folder / SOURCE_FILE).exists():
        return None
    if spec.path is not None:
        vae = _load(Path(spec.path), f"{experiment.name}, vae: path")
        _check_fits(vae, experiment.envs[0])
    else:
        env = gym.make(experiment.envs[0])
        vae = ConvVAE(_config(env, spec.train or {}))
        env.close()
    return vae, _record(spec, vae)


def experiment_vae(experiment: Experiment, root: str | Path) -> dict[str, Any] | None:
    """The experiment's VAE as its runs record it (``RunSpec.vae``: the reward, the VAE's
    config and the hash of its weights), after training it into, or copying it to,
    ``<root>/<experiment>/vae/`` when it is not there yet. None without a ``vae:``.

    :raises ConfigError: if the VAE saved there came from another spec or has other
        weights than ``vae: path``, if that path holds no readable VAE, or if the VAE does
        not take the env's images
    """
    spec = experiment.vae
    if spec is None:
        return None
    folder = Path(root).resolve() / experiment.name / "vae"
    saved, source = folder / "vae", folder / SOURCE_FILE
    found = json.loads(source.read_text()) if source.exists() else None
    if spec.path is not None:
        vae = _load(Path(spec.path), f"{experiment.name}, vae: path")
        if found is None:
            vae.save(saved)
            write_json(source, {"copied_from": str(Path(spec.path).resolve())})
        elif weights_sha256(_load(saved, str(folder))) != weights_sha256(vae):
            raise ConfigError(
                f"{folder} holds another VAE (from {found}) than {spec.path}; "
                "use another --root or remove it"
            )
    elif found is None:
        vae = _train(experiment, spec.train or {}, folder)
        vae.save(saved)
        write_json(source, {"train": spec.train})
    elif found != {"train": spec.train}:
        raise ConfigError(
            f"{folder} holds a VAE from {found}, this experiment trains one with "
            f"{spec.train}; use another --root or remove it"
        )
    else:
        vae = _load(saved, str(folder))
    _check_fits(vae, experiment.envs[0])
    return _record(spec, vae)


def run_vae(spec: RunSpec) -> ConvVAE | None:
    """The VAE of ``spec``'s experiment (None for state envs).

    :raises ConfigError: if its weights are not those the run was checked with
    """
    if spec.vae is None:
        return None
    vae = _load(spec.vae_path, spec.name)
    found = weights_sha256(vae)
    if found != spec.vae["weights_sha256"]:
        raise ConfigError(
            f"{spec.name}: the VAE at {spec.vae_path} has changed since the grid was checked "
            f"(weights {found[:12]}, expected {spec.vae['weights_sha256'][:12]})"
        )
    return vae


def make_env(spec: RunSpec, env_id: str, vae: ConvVAE | None, seed: int | None = None) -> VecEnv:
    """One env of ``env_id``, as a latent goal env when the run has a VAE."""
    env = make_vec_env(env_id, n_envs=1, seed=seed)
    if vae is None:
        return env
    return VecLatentGoalWrapper(env, vae, reward=spec.vae["reward"])  # type: ignore[index]


class EpisodeTrueStates(VecEnvWrapper):
    """Records the true start and goal of every episode that ends, in the order they end
    (with one env, ``evaluate_goal_policy``'s): the oracle's input on image envs, whose
    observations carry latents. Reads the reset ``info`` of the innermost VecEnv; a
    :meth:`reset` starts a new record.

    :param venv: a VecEnv of image goal envs (their ``info`` holds the true states)
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.starts: list[np.ndarray] = []
        self.goals: list[np.ndarray] = []
        self._current: list[tuple[np.ndarray, np.ndarray]] = []

    def _episode(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        info = self.venv.unwrapped.reset_infos[index]
        return np.array(info["state_observation"]), np.array(info["state_desired_goal"])

    def reset(self) -> Any:
        obs = self.venv.reset()
        self.starts, self.goals = [], []
        self._current = [self._episode(index) for index in range(self.num_envs)]
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        for index in np.flatnonzero(dones):
            start, goal = self._current[index]
            self.starts.append(start)
            self.goals.append(goal)
            self._current[index] = self._episode(index)  # the auto-reset's next episode
        return obs, rewards, dones, infos
