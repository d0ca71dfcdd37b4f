"""Markdown tables of an experiment from its CSVs alone: for each env, one row per
evaluation and one column per evaluation point, each cell the mean over seeds and the
seeds' values (what ``docs/results.md`` quotes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sb3_ptp.experiments.metrics import METRICS
from sb3_ptp.experiments.plots import Curves, read_curves

#: The CSV columns a table can show: the metrics and the seconds spent.
COLUMNS = (*METRICS, "train_wall_s", "eval_wall_s")


def _cell(values: list[float], percent: bool) -> str:
    if not values:
        return ""
    show = (lambda v: f"{100 * v:.0f}%") if percent else (lambda v: f"{v:.2f}")
    mean = show(float(np.mean(values)))
    return mean if len(values) == 1 else f"{mean} ({' / '.join(show(v) for v in values)})"


def metric_table(curves: Curves, env: str, metric: str) -> str:
    """One env's table of ``metric`` (rates in percent), seeds in increasing order."""
    rows = {label: seeds for (curve_env, label), seeds in curves.items() if curve_env == env}
    if not rows:
        raise KeyError(f"no evaluations of env {env!r}")
    steps = sorted({step for seeds in rows.values() for run in seeds.values() for step in run})
    percent = metric.startswith("success")
    lines = [
        f"| {metric} | " + " | ".join(f"{step:,}" for step in steps) + " |",
        "| --- " * (len(steps) + 1) + "|",
    ]
    for label, seeds in sorted(rows.items()):
        cells = [
            _cell([seeds[seed][step] for seed in sorted(seeds) if step in seeds[seed]], percent)
            for step in steps
        ]
        count = f"{len(seeds)} seed" + ("s" if len(seeds) > 1 else "")
        lines.append(f"| `{label}` ({count}) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def experiment_tables(name: str, root: str | Path, metrics: tuple[str, ...]) -> str:
    """Every env's tables of ``metrics`` for experiment ``name`` under ``root``.

    :raises FileNotFoundError: if the experiment has no CSV under ``root``
    """
    parts = []
    for metric in metrics:
        curves = read_curves(root, name, metric)
        if not curves:
            raise FileNotFoundError(f"no evaluations with {metric!r} under {Path(root) / name}")
        for env in sorted({env for env, _ in curves}):
            parts.append(f"{env.replace('_', '/', 1)}\n\n{metric_table(curves, env, metric)}")
    return "\n\n".join(parts)
