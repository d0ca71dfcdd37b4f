"""Pieces every gym_ptp goal env shares: action validation, distances, image spaces."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")
TASKS = ("train", "test")
REWARD_TYPES = ("dense", "sparse")


def check_env_arguments(
    task: str, reward_type: str, render_mode: str | None, tasks: tuple[str, ...] = TASKS
) -> None:
    """Raise ``ValueError`` naming the bad constructor argument of a gym_ptp env."""
    if task not in tasks:
        raise ValueError(f"task must be one of {tasks}, got {task!r}")
    if reward_type not in REWARD_TYPES:
        raise ValueError(f"reward_type must be one of {REWARD_TYPES}, got {reward_type!r}")
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")


def check_action(action: Any) -> tuple[float, float]:
    """Validate a 2-D action and clip it to ``[-1, 1]^2``.

    Raises ``ValueError`` showing the received value for non-numeric or complex input,
    a shape other than ``(2,)`` and NaN or infinite entries.
    """
    try:
        values = np.asarray(action)
        real = np.issubdtype(values.dtype, np.integer) or np.issubdtype(values.dtype, np.floating)
        if not real:
            raise TypeError(values.dtype)
        values = values.astype(np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"action must be a real array of shape (2,), got {action!r}") from error
    if values.shape != (2,):
        raise ValueError(f"action must have shape (2,), got shape {values.shape}: {action!r}")
    ax, ay = values.tolist()
    if not (math.isfinite(ax) and math.isfinite(ay)):
        raise ValueError(f"action must be finite, got {action!r}")
    return min(max(ax, -1.0), 1.0), min(max(ay, -1.0), 1.0)


def goal_distance(achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
    """Euclidean distance over the last axis in float64, for any batch shape.

    Step rewards use ``point_distance``, which gives bit-identical results for one
    pair, so relabelled rewards equal the rewards the env returned.
    """
    diff = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, np.float64)
    return np.sqrt(np.sum(diff * diff, axis=-1))


def point_distance(ax: float, ay: float, bx: float, by: float) -> float:
    """Distance of two 2-D points, computed exactly as ``goal_distance`` does."""
    dx, dy = ax - bx, ay - by
    return math.sqrt(dx * dx + dy * dy)


def image_goal_space(image_size: int) -> spaces.Dict:
    """The Dict space of an image goal env: three ``(size, size, 3)`` uint8 images."""
    if image_size < 8:
        raise ValueError(f"image_size must be at least 8 pixels, got {image_size}")
    image = spaces.Box(0, 255, shape=(image_size, image_size, 3), dtype=np.uint8)
    return spaces.Dict({key: image for key in GOAL_KEYS})


def image_goal_observation(image: np.ndarray, goal_image: np.ndarray) -> dict[str, np.ndarray]:
    """The Dict observation of an image goal env: the current image as observation and
    achieved goal, the goal image as desired goal (copies, safe to store)."""
    return {"observation": image, "achieved_goal": image.copy(), "desired_goal": goal_image.copy()}


def with_true_states(info: dict[str, Any], state: np.ndarray, goal: np.ndarray) -> dict[str, Any]:
    """Add the true states an image env shows to its ``info`` (for Eq. 2 rewards)."""
    info["state_observation"] = state.copy()
    info["state_achieved_goal"] = state.copy()
    info["state_desired_goal"] = goal.copy()
    return info
