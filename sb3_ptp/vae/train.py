"""Train a :class:`~sb3_ptp.vae.model.ConvVAE` on a :class:`~sb3_ptp.vae.data.VAEDataset`:
Adam, minibatches of the 90% training split, the held-out loss after every epoch, a
fixed epoch budget or early stopping, TensorBoard scalars and a reconstruction grid."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch as th
from torch.utils.tensorboard import SummaryWriter
from tqdm.auto import tqdm

from sb3_ptp.common.validation import is_whole_number
from sb3_ptp.vae.data import VAEDataset
from sb3_ptp.vae.model import ConvVAE, images_to_tensor


@dataclass
class TrainingHistory:
    """Per-epoch means of the loss terms on the training and held-out samples."""

    train: list[dict[str, float]] = field(default_factory=list)
    held_out: list[dict[str, float]] = field(default_factory=list)
    seconds: float = 0.0
    images_per_second: float = 0.0
    stopped_early: bool = False


def reconstruction_grid(model: ConvVAE, images: np.ndarray) -> np.ndarray:
    """uint8 picture: the input images on the top row, their reconstructions below."""
    latents = model.embed(images)
    rows = [
        np.concatenate(list(images), axis=1),
        np.concatenate(list(model.decode_images(latents)), axis=1),
    ]
    return np.concatenate(rows, axis=0)


def _batch(model: ConvVAE, dataset: VAEDataset, rows: np.ndarray) -> dict[str, th.Tensor]:
    samples = dataset.samples[np.sort(rows)]
    size = model.config.image_size
    return {
        "images": images_to_tensor(np.ascontiguousarray(samples["image"]), size),
        "actions": th.as_tensor(np.ascontiguousarray(samples["action"])),
        "next_images": images_to_tensor(np.ascontiguousarray(samples["next_image"]), size),
    }


def _check_compatible(model: ConvVAE, dataset: VAEDataset) -> None:
    size = model.config.image_size
    if dataset.image_shape != (size, size, 3):
        raise ValueError(
            f"dataset images are {dataset.image_shape}, the VAE takes ({size}, {size}, 3)"
        )
    if model.config.action_dim and dataset.action_dim != model.config.action_dim:
        raise ValueError(
            f"dataset actions have {dataset.action_dim} dimensions, the VAE's dynamics "
            f"{model.config.action_dim}"
        )


@th.no_grad()
def held_out_loss(
    model: ConvVAE, dataset: VAEDataset, rows: np.ndarray, batch_size: int = 256
) -> dict[str, float]:
    """Mean loss terms over ``rows`` of the dataset (eval mode, one sampled latent each)."""
    model.eval()
    totals: dict[str, float] = {}
    for start in range(0, len(rows), batch_size):
        chunk = rows[start : start + batch_size]
        terms = model.loss(**_batch(model, dataset, chunk))
        for key, value in terms.items():
            totals[key] = totals.get(key, 0.0) + float(value) * len(chunk)
    return {key: value / len(rows) for key, value in totals.items()}


def train_vae(
    model: ConvVAE,
    dataset: VAEDataset,
    epochs: int = 50,
    batch_size: int = 128,
    learning_rate: float = 1e-3,
    test_fraction: float = 0.1,
    patience: int | None = None,
    tensorboard_log: str | Path | None = None,
    progress_bar: bool = True,
    seed: int = 0,
) -> TrainingHistory:
    """Fit ``model`` to ``dataset`` and store the latent prior in its config.

    :param epochs: passes over the training split (the budget)
    :param batch_size: minibatch size (the authors': 128)
    :param learning_rate: Adam's learning rate (the authors': 1e-3)
    :param test_fraction: held-out share (the authors': 0.1)
    :param patience: stop once this many epochs in a row brought no better held-out loss
        (0 and 1 alike: at the first such epoch; None: run every epoch)
    :param tensorboard_log: folder for TensorBoard scalars and reconstruction grids
    :param progress_bar: show a tqdm bar over epochs
    :param seed: seed of the split, the minibatch order and the sampled latents
    :return: the per-epoch losses; the prior (mean and std of the held-out latent means)
        is written to ``model.config``
    :raises ValueError: if the dataset's images or actions do not fit the model, or
        ``patience`` is not a whole number >= 0
    """
    _check_compatible(model, dataset)
    if patience is not None and not (is_whole_number(patience) and patience >= 0):
        raise ValueError(f"patience must be an integer >= 0 or None, got {patience!r}")
    th.manual_seed(seed)
    rng = np.random.default_rng(seed)
    train_rows, test_rows = dataset.split(test_fraction, seed)
    optimizer = th.optim.Adam(model.parameters(), lr=learning_rate)
    writer = SummaryWriter(str(tensorboard_log)) if tensorboard_log is not None else None
    history = TrainingHistory()
    best, since_best = np.inf, 0
    started = time.perf_counter()
    grid_images = np.ascontiguousarray(dataset.samples["image"][np.sort(test_rows[:8])])
    for epoch in tqdm(range(epochs), disable=not progress_bar, desc="VAE epochs"):
        model.train()
        order = rng.permutation(train_rows)
        sums: dict[str, float] = {}
        for start in range(0, len(order), batch_size):
            terms = model.loss(**_batch(model, dataset, order[start : start + batch_size]))
            optimizer.zero_grad()
            terms["loss"].backward()
            optimizer.step()
            for key, value in terms.items():
                sums[key] = sums.get(key, 0.0) + value.item() * min(batch_size, len(order) - start)
        history.train.append({key: value / len(order) for key, value in sums.items()})
        history.held_out.append(held_out_loss(model, dataset, test_rows))
        if writer is not None:
            for split, terms in (("train", history.train[-1]), ("held_out", history.held_out[-1])):
                for key, value in terms.items():
                    writer.add_scalar(f"vae/{split}_{key}", value, epoch)
            writer.add_image(
                "vae/reconstructions",
                reconstruction_grid(model, grid_images),
                epoch,
                dataformats="HWC",
            )
        loss = history.held_out[-1]["loss"]
        best, since_best = (loss, 0) if loss < best else (best, since_best + 1)
        if patience is not None and since_best >= max(patience, 1):
            history.stopped_early = True
            break
    history.seconds = time.perf_counter() - started
    history.images_per_second = len(history.train) * len(train_rows) / max(history.seconds, 1e-9)
    if writer is not None:
        writer.close()
    test_images = np.ascontiguousarray(dataset.samples["image"][np.sort(test_rows)])
    latents = np.concatenate(
        [model.embed(test_images[i : i + 256]) for i in range(0, len(test_images), 256)]
    )
    model.config.prior_mean = latents.mean(axis=0).tolist()
    model.config.prior_std = latents.std(axis=0).tolist()
    return history
