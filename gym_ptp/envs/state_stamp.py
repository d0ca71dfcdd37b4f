"""Exact true state carried inside observation images.

SB3's ``HerReplayBuffer`` relabels image goals and then calls
``compute_reward(achieved_goal, desired_goal, info)`` with nothing but the images. To
give such relabelled goals the true-state reward (paper Eq. 2), every image env writes
the float32 true state it shows into the least significant bit of the first
``32 * state_dim`` bytes of the image (row-major, channel-last). That changes those
bytes by at most one intensity level, invisible to a person and to a VAE, and any
buffer that stores the uint8 image carries the state along with it exactly.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np

BITS_PER_VALUE = 32
ArrayT = TypeVar("ArrayT")


def clear_stamp(images: ArrayT) -> ArrayT:
    """``images`` (uint8 numpy arrays or torch tensors) with the stamp's bit cleared in
    every byte: what the pixels draw, the same for every state they carry."""
    return images & 0xFE


def stamp_state(image: np.ndarray, state: np.ndarray) -> np.ndarray:
    """Write ``state`` (float32) into the low bits of ``image`` in place and return it."""
    bits = np.unpackbits(np.ascontiguousarray(state, dtype=np.float32).view(np.uint8))
    flat = image.reshape(-1)
    if bits.size > flat.size:
        raise ValueError(f"image of {flat.size} bytes cannot carry {bits.size} state bits")
    flat[: bits.size] = clear_stamp(flat[: bits.size]) | bits
    return image


def read_state(images: np.ndarray, state_dim: int, image_shape: tuple[int, ...]) -> np.ndarray:
    """Recover the float32 states stamped into a batch of images of ``image_shape``
    (height, width, channels).

    Channel-first batches ``(*batch, channels, height, width)``, as SB3 stores images
    after ``VecTransposeImage``, are read too: the transpose moves bytes exactly.

    :param images: uint8 array of shape ``(*batch, *image_shape)`` or channel-first.
    :return: array of shape ``(*batch, state_dim)``, float32.
    """
    images = np.asarray(images)
    height, width, channels = image_shape
    tail = images.shape[-3:] if images.ndim >= 3 else ()
    if images.dtype == np.uint8 and tail == (channels, height, width) and tail != image_shape:
        images = np.moveaxis(images, -3, -1)
    elif images.dtype != np.uint8 or tail != image_shape:
        raise ValueError(
            f"expected uint8 images of shape (..., {height}, {width}, {channels}) or "
            f"(..., {channels}, {height}, {width}), got {images.dtype} array of shape "
            f"{images.shape}"
        )
    batch_shape = images.shape[:-3]
    n_bits = BITS_PER_VALUE * state_dim
    flat = np.ascontiguousarray(images).reshape(-1, height * width * channels)[:, :n_bits] & 1
    states = np.packbits(flat, axis=-1).view(np.float32)
    return states.reshape(*batch_shape, state_dim)
