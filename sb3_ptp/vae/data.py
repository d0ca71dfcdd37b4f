"""VAE training data from any image goal env: (o_t, a_t, o_t+1) triples with true states.

Each sample resets the env (its training distribution: a uniformly drawn valid state),
takes a few random actions, records the image ``o_t`` and true state, takes one more
random action ``a_t`` and records ``o_t+1``: image pairs for the VAE and, with the
action, for the linear latent dynamics of paper Eq. 5. Everything lives in one ``.npy``
file of a structured array (uint8 images), which ``VAEDataset.load`` memory-maps.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

#: random actions taken after each reset before ``o_t`` is recorded: 0 .. this many
RANDOM_STEPS = 5


def _sample_dtype(image_shape: tuple[int, ...], action_dim: int, state_dim: int) -> np.dtype:
    return np.dtype(
        [
            ("image", np.uint8, image_shape),
            ("action", np.float32, (action_dim,)),
            ("next_image", np.uint8, image_shape),
            ("state", np.float32, (state_dim,)),
            ("next_state", np.float32, (state_dim,)),
        ]
    )


class VAEDataset:
    """Image transitions ``(image, action, next_image)`` with their true states.

    :param samples: structured array with fields ``image``, ``action``, ``next_image``
        (uint8, ``(H, W, 3)``), ``state`` and ``next_state``
    :raises ValueError: for an empty array, missing fields or images that are not uint8
        ``(H, W, 3)``
    """

    FIELDS = ("image", "action", "next_image", "state", "next_state")

    def __init__(self, samples: np.ndarray) -> None:
        names = samples.dtype.names or ()
        missing = [field for field in self.FIELDS if field not in names]
        if missing:
            raise ValueError(f"a VAE dataset needs the fields {self.FIELDS}; missing {missing}")
        if samples.ndim != 1 or len(samples) == 0:
            raise ValueError(
                f"a VAE dataset needs a non-empty 1-D array, got shape {samples.shape}"
            )
        image = samples.dtype["image"]
        if image.base != np.uint8 or len(image.shape) != 3 or image.shape[-1] != 3:
            raise ValueError(f"dataset images must be uint8 (H, W, 3), got {image}")
        self.samples = samples

    def __len__(self) -> int:
        return len(self.samples)

    @property
    def image_shape(self) -> tuple[int, int, int]:
        return self.samples.dtype["image"].shape

    @property
    def action_dim(self) -> int:
        return self.samples.dtype["action"].shape[0]

    def split(self, test_fraction: float = 0.1, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Shuffled indices of the training and held-out samples (paper: 90/10)."""
        if not 0 < test_fraction < 1:
            raise ValueError(f"test_fraction must lie in (0, 1), got {test_fraction}")
        order = np.random.default_rng(seed).permutation(len(self))
        n_test = max(1, int(round(test_fraction * len(self))))
        if n_test >= len(self):
            raise ValueError(f"{len(self)} samples are too few to hold {n_test} out")
        return order[n_test:], order[:n_test]

    def save(self, path: str | Path) -> Path:
        """Write the dataset to one ``.npy`` file (the suffix is added if missing)."""
        path = Path(path).with_suffix(".npy")
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, self.samples)
        return path

    @classmethod
    def load(cls, path: str | Path, mmap: bool = True) -> VAEDataset:
        """Read a saved dataset, memory-mapped by default (samples are read on access).

        :raises ValueError: if the file is not a VAE dataset (corrupt, truncated or of
            another layout)
        """
        path = Path(path)
        try:
            samples = np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
        except (ValueError, OSError, EOFError) as error:
            raise ValueError(f"{path} is not a readable VAE dataset: {error}") from error
        return cls(samples)


def collect_dataset(
    env: gym.Env,
    n_samples: int,
    random_steps: int = RANDOM_STEPS,
    seed: int | None = None,
    progress_bar: bool = True,
) -> VAEDataset:
    """Collect ``n_samples`` image transitions from an image goal env of the suite.

    :param env: an env whose observation ``"observation"`` is a uint8 image and whose
        ``info["state_observation"]`` is the true state (the ``ptp/...-Image`` ids)
    :param n_samples: number of samples
    :param random_steps: most random actions between the reset and ``o_t``
    :param seed: seed of the resets and actions
    :param progress_bar: show a tqdm progress bar
    :raises ValueError: for an env without image observations or true states
    """
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    space = getattr(env.observation_space, "spaces", {}).get("observation")
    if not (
        isinstance(space, gym.spaces.Box)
        and space.dtype == np.uint8
        and len(space.shape) == 3
        and space.shape[-1] == 3
    ):
        raise ValueError(
            f"collect_dataset needs an image goal env (uint8 (H, W, 3) observations), got "
            f"observation space {space}: use a ptp/...-Image id"
        )
    rng = np.random.default_rng(seed)
    env.action_space.seed(None if seed is None else seed + 1)
    obs, info = env.reset(seed=seed)
    if "state_observation" not in info:
        raise ValueError("the env's info has no 'state_observation' (the true state)")
    state_dim = np.asarray(info["state_observation"]).shape[0]
    action_dim = env.action_space.shape[0]
    samples = np.zeros(n_samples, dtype=_sample_dtype(space.shape, action_dim, state_dim))
    for index in tqdm(range(n_samples), disable=not progress_bar, desc="VAE data"):
        obs, info = env.reset()
        for _ in range(rng.integers(0, random_steps + 1)):
            obs, _, _, _, info = env.step(env.action_space.sample())
        action = env.action_space.sample()
        sample = samples[index]
        sample["image"], sample["state"] = obs["observation"], info["state_observation"]
        next_obs, _, _, _, next_info = env.step(action)
        sample["action"] = action
        sample["next_image"] = next_obs["observation"]
        sample["next_state"] = next_info["state_observation"]
    return VAEDataset(samples)
