"""Picture of a planned pointmass episode: the U-wall, the path and every plan's sub-goals
(on the map of ``gym_ptp.plotting``)."""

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


def plot_pointmass_plan(
    path: np.ndarray,
    plans: Sequence[Plan],
    goal: np.ndarray | None = None,
    filename: str | Path | None = None,
    title: str | None = None,
    reference_path: np.ndarray | None = None,
) -> Figure:
    """Draw the pointmass arena with the disc's ``path`` ``(n, 2)`` and each plan's
    sub-goals (the chain start -> sub-goals -> goal, dashed, one colour per plan).

    :param path: positions visited during the episode
    :param plans: the plans made in the episode (``PlanningWrapper.episode_plans[i]``)
    :param goal: the episode's goal (default: the first plan's goal)
    :param filename: if given, the figure is saved there as PNG (and closed)
    :param title: figure title
    :param reference_path: waypoints of a path to compare with (e.g. the oracle's
        ``gym_ptp.geometry.shortest_path(...).waypoints``), drawn grey and dashed
    :return: the matplotlib figure
    """
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    if goal is None:
        if not plans:
            raise ValueError("give the goal, or at least one plan")
        goal = plans[0].goal
    fig, ax = plt.subplots(figsize=(5, 5))
    draw_pointmass_map(ax)
    if reference_path is not None:
        ax.plot(*np.asarray(reference_path).T, ":", color="0.5", lw=1.5, label="shortest path")
    colours = plt.cm.viridis(np.linspace(0.0, 0.85, max(len(plans), 1)))
    for index, (plan, colour) in enumerate(zip(plans, colours, strict=False)):
        if not len(plan.subgoals):
            continue
        chain = np.vstack([plan.start, plan.subgoals, plan.goal])
        ax.plot(chain[:, 0], chain[:, 1], "--", color=colour, lw=1, alpha=0.8)
        ax.scatter(
            plan.subgoals[:, 0],
            plan.subgoals[:, 1],
            color=colour,
            marker="D",
            s=30,
            zorder=3,
            label=f"plan at step {plan.step}",
        )
        for k, subgoal in enumerate(plan.subgoals):
            ax.annotate(
                f"{index}.{k + 1}", subgoal, fontsize=7, xytext=(3, 3), textcoords="offset points"
            )
    ax.plot(path[:, 0], path[:, 1], "-", color="tab:red", lw=2, label="path")
    ax.scatter(*path[0], color="tab:red", marker="o", s=60, zorder=4, label="start")
    ax.scatter(
        *np.asarray(goal)[:2],
        color="gold",
        edgecolor="k",
        marker="*",
        s=250,
        zorder=4,
        label="goal",
    )
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=3, fontsize=7, markerscale=0.6)
    if title:
        ax.set_title(title)
    return save_figure(fig, filename)


def save_figure(fig: Figure, filename: str | Path | None) -> Figure:
    """Lay ``fig`` out and, if ``filename`` is given, save it there as PNG and close it."""
    fig.tight_layout()
    if filename is not None:
        Path(filename).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(filename, dpi=120)
        plt.close(fig)
    return fig
