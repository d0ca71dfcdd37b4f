"""Matplotlib drawing of the pointmass map (walls and arena), for pictures of episodes."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from gym_ptp import geometry  # noqa: E402


def draw_pointmass_map(ax: plt.Axes) -> None:
    """Draw the arena and the U-shaped wall (true wall extents, not the inflated ones)."""
    half = geometry.ARENA_HALF_WIDTH
    ax.add_patch(Rectangle((-half, -half), 2 * half, 2 * half, fill=False, lw=2))
    t = geometry.WALL_THICKNESS / 2
    for x0, x1, y0, y1 in geometry.WALL_SEGMENTS:
        ax.add_patch(Rectangle((x0 - t, y0 - t), x1 - x0 + 2 * t, y1 - y0 + 2 * t, color="0.15"))
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
