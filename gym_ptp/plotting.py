"""Matplotlib pictures of the pointmass map: walls, start, goal, paths and sub-goals."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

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


def plot_pointmass_episode(
    path: np.ndarray,
    goal: np.ndarray,
    filename: str,
    title: str = "",
    reference_path: np.ndarray | None = None,
    subgoals: Sequence[np.ndarray] = (),
) -> str:
    """Save a PNG of one episode: the visited positions, start, goal, optionally the
    oracle's shortest path and the sub-goals of each replanning."""
    fig, ax = plt.subplots(figsize=(5, 5))
    draw_pointmass_map(ax)
    path = np.asarray(path)
    if reference_path is not None:
        ax.plot(*np.asarray(reference_path).T, "--", color="0.55", lw=1.5, label="shortest path")
    ax.plot(*path.T, "-", color="tab:blue", lw=2, label="agent")
    for index, plan in enumerate(subgoals):
        plan = np.asarray(plan)
        ax.plot(*plan.T, "x", color="tab:orange", ms=8, mew=2,
                label="sub-goals" if index == 0 else None)
    ax.add_patch(Circle(path[0], geometry.POINT_RADIUS, color="tab:blue", alpha=0.4))
    ax.add_patch(Circle(goal, geometry.POINT_RADIUS, color="tab:green", alpha=0.5))
    ax.plot(*path[0], "o", color="tab:blue", label="start")
    ax.plot(*goal, "*", color="tab:green", ms=14, label="goal")
    ax.legend(loc="lower center", fontsize=8, ncol=3, bbox_to_anchor=(0.5, -0.16))
    if title:
        ax.set_title(title)
    fig.savefig(filename, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return filename
