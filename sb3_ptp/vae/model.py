"""The convolutional VAE of the image experiments, with linear latent dynamics (Eq. 5).

Default layout (the authors' for 48x48x3): encoder convolutions 3->16 (kernel 5,
stride 3), 16->32 (3, 2), 32->64 (3, 2), each with batch norm and ReLU, flattened (576
values at 48 pixels), linear heads for the mean and log-variance (variance floored at
1e-4); the decoder mirrors it with transposed convolutions and a sigmoid output. The
reconstruction term is the Bernoulli log-likelihood (binary cross-entropy summed over
pixels), weighted against beta times the KL divergence to N(0, I).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from torch import nn

from gym_ptp.envs.state_stamp import clear_stamp
from sb3_ptp.common.weights import load_weights, read_config, save_weights

#: the smallest variance of the encoder's Gaussian
MIN_VARIANCE = 1e-4
#: the layers' (channels, kernel, stride), input side first
DEFAULT_LAYERS = ((16, 5, 3), (32, 3, 2), (64, 3, 2))


@dataclass
class VAEConfig:
    """Everything needed to rebuild a :class:`ConvVAE` (saved next to its weights).

    :param image_size: side of the square input images
    :param latent_dim: size of the latent space
    :param beta: weight of the KL term (7.5 for the pointmass)
    :param layers: ``(channels, kernel, stride)`` of each encoder convolution
    :param action_dim: action size of the linear dynamics (0: no dynamics model)
    :param dynamics_weight: weight of the linear dynamics loss (Eq. 5; the authors': 0)
    :param prior_mean: mean of the held-out latent means (set by training): the centre
        of the latent prior that planning samples from
    :param prior_std: their standard deviation
    """

    image_size: int = 48
    latent_dim: int = 16
    beta: float = 7.5
    layers: tuple[tuple[int, int, int], ...] = DEFAULT_LAYERS
    action_dim: int = 0
    dynamics_weight: float = 0.0
    prior_mean: list[float] | None = field(default=None)
    prior_std: list[float] | None = field(default=None)

    def __post_init__(self) -> None:
        self.layers = tuple(tuple(int(v) for v in layer) for layer in self.layers)  # type: ignore[assignment]
        if self.latent_dim < 1 or self.image_size < 1:
            raise ValueError(f"latent_dim and image_size must be >= 1: {self}")
        if self.beta < 0 or self.dynamics_weight < 0:
            raise ValueError(f"beta and dynamics_weight must be >= 0: {self}")
        if self.dynamics_weight > 0 and self.action_dim < 1:
            raise ValueError("dynamics_weight > 0 needs action_dim >= 1 (the dynamics' input)")
        sizes = conv_sizes(self.image_size, self.layers)
        if sizes[-1] < 1:
            raise ValueError(f"images of {self.image_size} pixels are too small for {self.layers}")


def conv_sizes(image_size: int, layers: tuple[tuple[int, int, int], ...]) -> list[int]:
    """Spatial size after each convolution (input first)."""
    sizes = [image_size]
    for _, kernel, stride in layers:
        sizes.append((sizes[-1] - kernel) // stride + 1)
    return sizes


def images_to_tensor(images: np.ndarray | th.Tensor, image_size: int) -> th.Tensor:
    """uint8 images ``(n, H, W, 3)`` or ``(n, 3, H, W)`` as floats ``(n, 3, H, W)`` in
    [0, 1], with the lowest bit cleared: the image envs stamp the true state there
    (``gym_ptp.envs.state_stamp``), and no true state may reach the encoder.

    :raises ValueError: for another dtype or shape
    """
    images = th.as_tensor(images)
    if images.dtype != th.uint8 or images.ndim != 4:
        raise ValueError(
            f"expected a batch of uint8 images (n, {image_size}, {image_size}, 3) or "
            f"(n, 3, {image_size}, {image_size}), got {images.dtype} of shape {tuple(images.shape)}"
        )
    if tuple(images.shape[1:]) == (image_size, image_size, 3):
        images = images.permute(0, 3, 1, 2)
    elif tuple(images.shape[1:]) != (3, image_size, image_size):
        raise ValueError(
            f"expected images of {image_size}x{image_size}x3, got shape {tuple(images.shape)}"
        )
    return clear_stamp(images).float().div_(255.0)


def _check_finite(latents: np.ndarray) -> np.ndarray:
    """``latents``, unless some are NaN or inf (a broken model): then a clear error."""
    if not np.isfinite(latents).all():
        raise FloatingPointError("the VAE produced NaN or inf latents: is the model broken?")
    return latents


def linear_dynamics_loss(
    latents: th.Tensor, actions: th.Tensor, next_latents: th.Tensor, dynamics: nn.Linear
) -> th.Tensor:
    """Paper Eq. 5: the mean squared distance ``|A z_t + B a_t + c - z_t+1|^2`` with the
    learned linear map ``dynamics`` (input ``[z_t, a_t]``, weight ``[A, B]``, bias ``c``)."""
    predicted = dynamics(th.cat([latents, actions], dim=1))
    return (predicted - next_latents).square().sum(dim=1).mean()


class ConvVAE(nn.Module):
    """Convolutional VAE with an optional linear latent dynamics model.

    :param config: the layout (see :class:`VAEConfig`)
    """

    def __init__(self, config: VAEConfig | None = None, **kwargs: Any) -> None:
        super().__init__()
        self.config = config if config is not None else VAEConfig(**kwargs)
        layers, sizes = self.config.layers, conv_sizes(self.config.image_size, self.config.layers)
        encoder: list[nn.Module] = []
        channels = 3
        for out_channels, kernel, stride in layers:
            encoder += [
                nn.Conv2d(channels, out_channels, kernel, stride),
                nn.BatchNorm2d(out_channels),
                nn.ReLU(),
            ]
            channels = out_channels
        self.encoder = nn.Sequential(*encoder, nn.Flatten())
        self._bottom = (channels, sizes[-1], sizes[-1])
        flat = channels * sizes[-1] ** 2
        latent = self.config.latent_dim
        self.mean_head = nn.Linear(flat, latent)
        self.log_var_head = nn.Linear(flat, latent)
        self.decoder_input = nn.Linear(latent, flat)
        decoder: list[nn.Module] = []
        for index in reversed(range(len(layers))):
            _, kernel, stride = layers[index]
            out_channels = 3 if index == 0 else layers[index - 1][0]
            padding = sizes[index] - ((sizes[index + 1] - 1) * stride + kernel)
            decoder.append(
                nn.ConvTranspose2d(channels, out_channels, kernel, stride, output_padding=padding)
            )
            if index > 0:
                decoder += [nn.BatchNorm2d(out_channels), nn.ReLU()]
            channels = out_channels
        self.decoder = nn.Sequential(*decoder, nn.Sigmoid())
        self.dynamics = (
            nn.Linear(latent + self.config.action_dim, latent) if self.config.action_dim else None
        )

    # ---------------------------------------------------------------- the VAE itself
    def encode(self, images: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Mean and log-variance ``(n, latent_dim)`` of float images ``(n, 3, H, W)``."""
        hidden = self.encoder(images)
        log_var = self.log_var_head(hidden).clamp(min=math.log(MIN_VARIANCE))
        return self.mean_head(hidden), log_var

    def decode(self, latents: th.Tensor) -> th.Tensor:
        """Images ``(n, 3, H, W)`` in [0, 1] (Bernoulli means) of latents ``(n, latent_dim)``."""
        return self.decoder(self.decoder_input(latents).reshape(-1, *self._bottom))

    def loss(
        self,
        images: th.Tensor,
        actions: th.Tensor | None = None,
        next_images: th.Tensor | None = None,
    ) -> dict[str, th.Tensor]:
        """The training loss and its terms, means over the batch: ``reconstruction``
        (BCE summed over pixels), ``kl`` and, with the next images and actions,
        ``dynamics`` (Eq. 5 on the encoder means); ``loss`` = reconstruction + beta kl
        + dynamics_weight dynamics."""
        mean, log_var = self.encode(images)
        latents = mean + th.randn_like(mean) * (0.5 * log_var).exp()
        reconstruction = F.binary_cross_entropy(self.decode(latents), images, reduction="none")
        terms = {
            "reconstruction": reconstruction.flatten(1).sum(dim=1).mean(),
            "kl": (0.5 * (mean.square() + log_var.exp() - 1.0 - log_var)).sum(dim=1).mean(),
        }
        loss = terms["reconstruction"] + self.config.beta * terms["kl"]
        if self.dynamics is not None and actions is not None and next_images is not None:
            next_mean, _ = self.encode(next_images)
            terms["dynamics"] = linear_dynamics_loss(mean, actions, next_mean, self.dynamics)
            loss = loss + self.config.dynamics_weight * terms["dynamics"]
        terms["loss"] = loss
        return terms

    # ----------------------------------------------------------------- for planning
    @th.no_grad()
    def embed(self, images: np.ndarray | th.Tensor) -> np.ndarray:
        """Encoder means (float32 ``(n, latent_dim)``) of uint8 images: the latent
        observations and goals the policy sees."""
        self.eval()
        mean, _ = self.encode(images_to_tensor(images, self.config.image_size))
        return _check_finite(mean.numpy())

    def _latents_to_tensor(self, latents: np.ndarray | th.Tensor) -> th.Tensor:
        """``latents`` as a float32 tensor, refused unless it is ``(n, latent_dim)``."""
        tensor = th.as_tensor(latents, dtype=th.float32)
        if tensor.ndim != 2 or tensor.shape[1] != self.config.latent_dim:
            raise ValueError(
                f"this VAE takes latents of shape (n, {self.config.latent_dim}), got "
                f"{tuple(tensor.shape)}: does its latent size match the policy's goals?"
            )
        return tensor

    @th.no_grad()
    def decode_images(self, latents: np.ndarray | th.Tensor) -> np.ndarray:
        """uint8 images ``(n, H, W, 3)`` of latents (for pictures of planned sub-goals)."""
        self.eval()
        images = self.decode(self._latents_to_tensor(latents))
        return (images.permute(0, 2, 3, 1) * 255.0).round().to(th.uint8).numpy()

    @th.no_grad()
    def project(self, latents: np.ndarray | th.Tensor) -> np.ndarray:
        """Paper Section 4: ``encode_mean(decode(z))`` for a batch of latents: the latent
        of the image the decoder draws, which lies where the encoder's data did."""
        self.eval()
        mean, _ = self.encode(self.decode(self._latents_to_tensor(latents)))
        return _check_finite(mean.numpy())

    @property
    def prior_mean(self) -> np.ndarray:
        """Mean of the held-out latent means (0 before training): CEM's first centre."""
        mean = self.config.prior_mean
        return np.zeros(self.config.latent_dim) if mean is None else np.asarray(mean)

    @property
    def prior_std(self) -> np.ndarray:
        """Their standard deviation (the paper's 1.5 before training): CEM's first spread."""
        std = self.config.prior_std
        return np.full(self.config.latent_dim, 1.5) if std is None else np.asarray(std)

    # ------------------------------------------------------------------ save / load
    def save(self, path: str | Path) -> Path:
        """Write ``<path>.pt`` (state dict) and ``<path>.json`` (config); returns the .pt."""
        return save_weights(self, self.config, path)

    @classmethod
    def load(cls, path: str | Path) -> ConvVAE:
        """Rebuild a saved VAE (``torch.load(weights_only=True)``).

        :raises ValueError: if the config or weights are missing, unreadable, or do not
            match each other
        """
        return load_weights(cls(read_config(path, VAEConfig, "VAE")), path, "VAE")
