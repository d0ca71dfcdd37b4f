"""Plots of an experiment like the paper's, from its CSVs alone: each metric against env
steps, mean and min-max over seeds, one PNG per env and metric with every evaluation on
it; and a GIF of one planned test episode per env from a saved checkpoint."""

from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path

import gymnasium as gym
import imageio.v3 as iio
import numpy as np

from sb3_ptp.experiments.registry import ENVS, EVALUATIONS
from sb3_ptp.experiments.runner import TEST_SEED_OFFSET, load_checkpoint, saved_spec
from sb3_ptp.vae.wrapper import LatentGoalWrapper

#: The metrics plotted (CSV columns) and their axis labels.
PLOTTED = {
    "success_final": "test-task success rate (final step)",
    "final_distance": "final distance to the goal",
}
GIF_FPS = 10

#: (env dir, curve label) -> seed -> env steps -> value
Curves = dict[tuple[str, str], dict[int, dict[int, float]]]


def _run_dirs(root: Path, name: str) -> list[Path]:
    return sorted(path.parent for path in (root / name).glob("*/*/seed*/evaluations.csv"))


def read_curves(root: str | Path, name: str, metric: str) -> Curves:
    """Every run's values of ``metric`` by env, evaluation and seed. An evaluation that
    several learners run is labelled ``learner/evaluation``."""
    runs = _run_dirs(Path(root), name)
    learners_of: dict[str, set[str]] = defaultdict(set)
    rows_of = {}
    for run in runs:
        with (run / "evaluations.csv").open(newline="") as file:
            rows_of[run] = list(csv.DictReader(file))
        for row in rows_of[run]:
            learners_of[row["evaluation"]].add(run.parent.parent.name)
    curves: Curves = defaultdict(lambda: defaultdict(dict))
    for run, rows in rows_of.items():
        learner, env, seed = run.parent.parent.name, run.parent.name, int(run.name[4:])
        for row in rows:
            evaluation = row["evaluation"]
            label = evaluation if len(learners_of[evaluation]) == 1 else f"{learner}/{evaluation}"
            if row[metric] != "":
                curves[env, label][seed][int(row["env_steps"])] = float(row[metric])
    return curves


def seed_band(seeds: dict[int, dict[int, float]]) -> dict[str, np.ndarray]:
    """A curve's env steps and, at each, the mean, min and max over the seeds that have a
    value there."""
    steps = sorted({step for values in seeds.values() for step in values})
    values = [[run[s] for run in seeds.values() if s in run] for s in steps]
    return {
        "steps": np.array(steps),
        "mean": np.array([np.mean(v) for v in values]),
        "low": np.array([min(v) for v in values]),
        "high": np.array([max(v) for v in values]),
    }


def plot_metric(
    curves: Curves, env: str, metric: str, path: Path, ylabel: str | None = None
) -> Path:
    """One panel: every evaluation's mean over seeds (line) and min-max (band); the y
    axis is labelled ``ylabel`` (default: the metric's label in :data:`PLOTTED`)."""
    import matplotlib.pyplot as plt  # here: the runner's other commands need no matplotlib

    from sb3_ptp.planning.plotting import save_figure

    fig, ax = plt.subplots(figsize=(6, 4))
    for (curve_env, label), seeds in sorted(curves.items()):
        if curve_env != env:
            continue
        band = seed_band(seeds)
        (line,) = ax.plot(
            band["steps"], band["mean"], marker="o", label=f"{label} ({len(seeds)} seeds)"
        )
        ax.fill_between(band["steps"], band["low"], band["high"], color=line.get_color(), alpha=0.2)
    ax.set_xlabel("env steps")
    ax.set_ylabel(ylabel or PLOTTED[metric])
    if metric.startswith("success"):
        ax.set_ylim(-0.03, 1.03)
    ax.set_title(env.replace("_", "/", 1))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)
    return path


def planned_episode_gif(run: Path, path: Path) -> Path | None:
    """A GIF of one test episode of the run's first planned evaluation on its last
    checkpoint (None when the run has no planned evaluation, or its last checkpoint was
    not kept, as in results kept without their models)."""
    spec = saved_spec(run)
    planned = [name for name in spec.evaluations if EVALUATIONS[name].planned] if spec else []
    checkpoint = load_checkpoint(run) if planned else None
    if checkpoint is None:
        return None
    model, vae, suite = checkpoint.model, checkpoint.vae, ENVS[spec.env_id]
    seed = TEST_SEED_OFFSET + spec.seed
    policy, _ = EVALUATIONS[planned[0]].policy(model, suite, spec.planner, seed, vae)
    env = gym.make(suite.test_id, render_mode="rgb_array")
    if vae is not None:  # the policy sees latents, the GIF the rendered view
        env = LatentGoalWrapper(env, vae, reward=spec.vae["reward"])  # type: ignore[index]
    obs, _ = env.reset(seed=seed)
    frames, done, start = [env.render()], False, True
    while not done:
        action, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
        obs, _, terminated, truncated, _ = env.step(action)
        frames.append(env.render())
        done, start = terminated or truncated, False
    env.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.stack(frames)[:, ::2, ::2], duration=1000 // GIF_FPS, loop=0)
    return path


def plot_experiment(
    name: str, root: str | Path, out: str | Path | None = None, gif: bool = True
) -> list[Path]:
    """Every panel of experiment ``name`` under ``root`` (and, with ``gif``, a planned
    episode per env), written to ``out`` (default ``<root>/<name>/plots``).

    :raises FileNotFoundError: if the experiment has no CSV under ``root``
    """
    root = Path(root)
    runs = _run_dirs(root, name)
    if not runs:
        raise FileNotFoundError(f"no evaluations.csv under {root / name}")
    out = Path(out) if out is not None else root / name / "plots"
    written = []
    for metric in PLOTTED:
        curves = read_curves(root, name, metric)
        for env in sorted({env for env, _ in curves}):
            written.append(plot_metric(curves, env, metric, out / f"{env}_{metric}.png"))
    if gif:
        for env in sorted({run.parent.name for run in runs}):
            for run in (r for r in runs if r.parent.name == env):
                made = planned_episode_gif(run, out / f"{env}_planned_episode.gif")
                if made is not None:
                    written.append(made)
                    break
    return written
