"""Pictures of the image pipeline: reconstructions, latents by true position, and the
decoded sub-goals of a planned pointmass episode next to its path."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from gym_ptp.plotting import draw_pointmass_map  # noqa: E402
from sb3_ptp.planning.plans import Plan  # noqa: E402
from sb3_ptp.planning.plotting import save_figure  # noqa: E402
from sb3_ptp.vae.model import ConvVAE  # noqa: E402


def plot_reconstructions(
    vae: ConvVAE, images: np.ndarray, filename: str | Path | None = None
) -> Figure:
    """Input images (top row) next to their reconstructions (bottom row)."""
    decoded = vae.decode_images(vae.embed(images))
    fig, axes = plt.subplots(2, len(images), figsize=(1.2 * len(images), 2.6), squeeze=False)
    for column, (image, reconstruction) in enumerate(zip(images, decoded, strict=True)):
        for row, picture in enumerate((image, reconstruction)):
            axes[row, column].imshow(picture)
            axes[row, column].axis("off")
    axes[0, 0].set_title("input", fontsize=8, loc="left")
    axes[1, 0].set_title("reconstruction", fontsize=8, loc="left")
    return save_figure(fig, filename)


def plot_latents_by_position(
    latents: np.ndarray, positions: np.ndarray, filename: str | Path | None = None
) -> Figure:
    """The latents' first two principal components, coloured by the true x and y."""
    centred = latents - latents.mean(axis=0)
    _, _, directions = np.linalg.svd(centred, full_matrices=False)
    points = centred @ directions[:2].T
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.6))
    for ax, dim, name in zip(axes, (0, 1), ("x", "y"), strict=True):
        scatter = ax.scatter(points[:, 0], points[:, 1], c=positions[:, dim], s=4, cmap="viridis")
        fig.colorbar(scatter, ax=ax, label=f"true {name}")
        ax.set_xlabel("latent PC 1")
        ax.set_ylabel("latent PC 2")
    return save_figure(fig, filename)


def plot_planned_subgoals(
    vae: ConvVAE,
    path: np.ndarray,
    plans: Sequence[Plan],
    goal: np.ndarray,
    subgoal_positions: Sequence[np.ndarray],
    filename: str | Path | None = None,
    title: str | None = None,
) -> Figure:
    """The path on the map with the true positions behind each plan's sub-goals, and a
    strip of the decoded sub-goal images of the plans (one row per plan, up to 4)."""
    shown = [plan for plan in plans if len(plan.subgoals)][:4]
    width = max([len(plan.subgoals) for plan in shown] + [0])
    fig = plt.figure(figsize=(5 + 1.3 * width, 5))
    grid = fig.add_gridspec(max(len(shown), 1), 1 + width, width_ratios=[4] + [1] * width)
    ax = fig.add_subplot(grid[:, 0])
    draw_pointmass_map(ax)
    ax.plot(*np.asarray(path).T, "-", color="tab:red", lw=2, label="path")
    ax.scatter(*np.asarray(path)[0], color="tab:red", s=50, zorder=4, label="start")
    ax.scatter(*goal, color="gold", edgecolor="k", marker="*", s=220, zorder=4, label="goal")
    for positions in subgoal_positions:
        if len(positions):
            ax.scatter(*np.asarray(positions).T, marker="D", s=25, color="tab:blue", zorder=3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=3, fontsize=7)
    for row, plan in enumerate(shown):
        for column, image in enumerate(vae.decode_images(plan.subgoals)):
            image_ax = fig.add_subplot(grid[row, 1 + column])
            image_ax.imshow(image)
            image_ax.set_title(f"step {plan.step}: {column + 1}", fontsize=7)
            image_ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=9)
    return save_figure(fig, filename)
