"""Markdown table of learning-benchmark JSON files (``pointmass_learning.py``,
``sawyer_learning.py``): per evaluation and checkpoint, the mean over seeds of each
metric, with the per-seed values; with ``--plot``, the first metric against env steps
as a PNG (mean and min-max over seeds, the experiment runner's panels).

    .venv/bin/python benchmarks/learning_table.py benchmarks/results/pointmass_learning*.json \\
        --metrics success_rate steps_to_success_over_oracle --plot docs/images/fig1.png
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

from sb3_ptp.experiments.plots import Curves, plot_metric


def collect(paths: list[str]) -> dict[tuple[str, int], dict[str, list[float | None]]]:
    """(evaluation, env steps) -> metric -> per-seed values, over all runs in ``paths``."""
    table: dict[tuple[str, int], dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for path in paths:
        for run in json.loads(Path(path).read_text())["runs"]:
            for point in run["checkpoints"]:
                for name, scores in point.items():
                    if isinstance(scores, dict):
                        for metric, value in scores.items():
                            table[(name, point["env_steps"])][metric].append(value)
                        table[(name, point["env_steps"])]["train_wall_s"].append(
                            point["train_wall_s"]
                        )
    return table


def curves(paths: list[str], metric: str, panel: str) -> Curves:
    """(``panel``, evaluation) -> seed -> env steps -> ``metric``, over all runs in
    ``paths`` (the runner's :data:`~sb3_ptp.experiments.plots.Curves`)."""
    found: Curves = defaultdict(lambda: defaultdict(dict))
    for path in paths:
        for run in json.loads(Path(path).read_text())["runs"]:
            for point in run["checkpoints"]:
                for name, scores in point.items():
                    if isinstance(scores, dict) and scores.get(metric) is not None:
                        found[panel, name][run["seed"]][point["env_steps"]] = scores[metric]
    return found


def _format(values: list[float | None]) -> str:
    known = [v for v in values if v is not None]
    if not known:
        return "n/a"
    mean = sum(known) / len(known)
    seeds = " / ".join("n/a" if v is None else f"{v:.2f}" for v in values)
    return f"{mean:.2f} ({seeds})" if len(values) > 1 else f"{mean:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+")
    parser.add_argument("--metrics", nargs="+", default=["success_rate"])
    parser.add_argument("--plot", help="PNG of the first metric against env steps")
    parser.add_argument("--title", default="", help="the plot's title")
    args = parser.parse_args()
    if args.plot:
        metric = args.metrics[0]
        found = curves(args.files, metric, args.title)
        print(plot_metric(found, args.title, metric, Path(args.plot), ylabel=metric))
    table = collect(args.files)
    columns = ["evaluation", "env steps", "seeds", *args.metrics, "train wall-clock s"]
    print("| " + " | ".join(columns) + " |")
    print("|" + " --- |" * len(columns))
    for (name, steps), metrics in sorted(table.items()):
        cells = [name, str(steps), str(len(metrics["success_rate"]))]
        cells += [_format(metrics.get(metric, [None])) for metric in args.metrics]
        cells.append(_format(metrics["train_wall_s"]))
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
