"""Markdown tables from ``planner_comparison.py`` JSON files: success (mean and per seed),
steps to success over the oracle's, and replanning latency next to its floor.

    .venv/bin/python benchmarks/planner_table.py benchmarks/results/planner_comparison_*.json
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np


def collect(paths: list[str]) -> dict[tuple[str, int, str, str], dict[int, dict]]:
    """(learner, env steps, task, evaluation) -> {seed: scores}."""
    cells: dict[tuple[str, int, str, str], dict[int, dict]] = defaultdict(dict)
    for path in paths:
        for run in json.loads(Path(path).read_text())["runs"]:
            for point in run["checkpoints"]:
                for key, scores in point.items():
                    if "/" in key:
                        task, name = key.split("/")
                        cells[(run["learner"], point["env_steps"], task, name)][run["seed"]] = (
                            scores
                        )
    return cells


def fmt(values: list[float | None], percent: bool = False, digits: int = 2) -> str:
    known = [v for v in values if v is not None]
    if not known:
        return "-"
    mean = float(np.mean(known))
    return f"{100 * mean:.0f}%" if percent else f"{mean:.{digits}f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+")
    args = parser.parse_args()
    cells = collect(args.files)
    print(
        "| learner | env steps | task | evaluation | success (per seed) | steps / oracle "
        "| plan ms (value floor ms) | sub-goals per plan |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for (learner, steps, task, name), by_seed in sorted(cells.items()):
        seeds = sorted(by_seed)
        rates = [by_seed[s]["success_rate"] for s in seeds]
        per_seed = ", ".join(f"s{seed}: {100 * rate:.0f}" for seed, rate in zip(seeds, rates))
        ratio = fmt([by_seed[s]["steps_to_success_over_oracle"] for s in seeds])
        if "plan_ms" in by_seed[seeds[0]]:
            plan = fmt([by_seed[s]["plan_ms"] for s in seeds], digits=0)
            floor = fmt([by_seed[s]["plan_value_ms"] for s in seeds], digits=0)
            latency = f"{plan} ({floor})"
            subgoals = fmt([by_seed[s]["mean_subgoals"] for s in seeds], digits=1)
        else:
            latency = subgoals = "-"
        print(
            f"| {learner} | {steps // 1000}k | {task} | {name} | {fmt(rates, True)} "
            f"({per_seed}) | {ratio} | {latency} | {subgoals} |"
        )


if __name__ == "__main__":
    main()
