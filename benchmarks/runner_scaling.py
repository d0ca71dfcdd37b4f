"""Wall-clock of the experiment runner against seeds, workers and backend (issue 12's
scale figures).

A reduced pointmass Figure 1 grid (``pointmass_fig1``'s TDM and TD3+HER learners, a
``--budget`` of env steps with an evaluation point half-way and at the end, ``--episodes``
per evaluation) is run from scratch, each time in a fresh root, through the command line
a user types (``python -m sb3_ptp.experiments run``): with 1, 2 and 3 seeds on 2 local
workers, 3 seeds on 1 local worker, and 3 seeds on a local Ray with 2 workers. The
configurations take turns over ``--repeats`` rounds. For each it reports the grid's
wall-clock, the runs' own seconds (``RunResult.wall_s``, printed by the command: each run's
work inside its process, without the process's start and imports) and their sum over the
wall-clock (how many runs' work was under way on average; median of the rounds' ratios).
What Ray adds is its grid's wall-clock minus the local one's at the same workers and
seeds, ``ray.init`` and its shutdown included; per run, that over the runs. Prints a table
and writes JSON.

    .venv/bin/python benchmarks/runner_scaling.py --budget 3000 --episodes 5 --repeats 2 \\
        --out benchmarks/results/runner_scaling.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from sb3_ptp.common.provenance import provenance
from sb3_ptp.experiments.config import CONFIG_DIR

#: (name, backend, workers, seeds) of each configuration.
CONFIGURATIONS = (
    ("local, 2 workers, 1 seed", "local", 2, [0]),
    ("local, 2 workers, 2 seeds", "local", 2, [0, 1]),
    ("local, 2 workers, 3 seeds", "local", 2, [0, 1, 2]),
    ("local, 1 worker, 3 seeds", "local", 1, [0, 1, 2]),
    ("ray, 2 workers, 3 seeds", "ray", 2, [0, 1, 2]),
)

#: A line the command prints per run: ``<name>: <steps> env steps (from <k>), <s> s``.
RUN_LINE = re.compile(r"^(\S+): \d+ env steps \(from \d+\), ([\d.]+) s$")


def grid_file(folder: Path, budget: int, episodes: int, seeds: list[int]) -> Path:
    """``pointmass_fig1`` reduced to its TDM and TD3+HER learners, ``budget`` env steps
    and ``seeds``, written as ``<folder>/scaling.yml``."""
    grid = yaml.safe_load((CONFIG_DIR / "experiments" / "pointmass_fig1.yml").read_text())
    learners = {name: grid["learners"][name] for name in ("tdm", "td3_her")}
    learners["tdm"]["evaluations"] = ["mf_tdm_short", "planning_tdm_valid"]
    for settings in learners.values():
        settings["hyperparams"]["buffer_size"] = budget
    grid.update(
        description="runner_scaling.py's reduced pointmass_fig1",
        seeds=seeds,
        budget=budget,
        eval_steps=[budget // 2, budget],
        episodes=episodes,
        learners=learners,
    )
    path = folder / "scaling.yml"
    path.write_text(yaml.safe_dump(grid))
    return path


def run_grid(path: Path, root: Path, backend: str, workers: int) -> dict[str, Any]:
    """Run the grid of ``path`` under ``root`` through the command line; its wall-clock
    and each run's own seconds."""
    command = [sys.executable, "-m", "sb3_ptp.experiments", "run", str(path)]
    command += ["--root", str(root), "--backend", backend, "--workers", str(workers)]
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{done.stderr[-3000:]}")
    runs = {}
    for line in done.stdout.splitlines():
        match = RUN_LINE.match(line.strip())
        if match:
            runs[match[1]] = float(match[2])
    if not runs:  # the command's output changed: no figure rather than a wrong one
        raise RuntimeError(f"no run lines in the output of {' '.join(command)}:\n{done.stdout}")
    return {"wall_s": round(wall, 2), "run_s": runs}


def summary(name: str, backend: str, workers: int, seeds: list[int], rounds: list[dict]) -> dict:
    """Medians over the rounds of one configuration."""
    walls = [r["wall_s"] for r in rounds]
    sums = [sum(r["run_s"].values()) for r in rounds]
    return {
        "configuration": name,
        "backend": backend,
        "workers": workers,
        "seeds": len(seeds),
        "runs": len(rounds[0]["run_s"]),
        "wall_s": statistics.median(walls),
        "wall_s_rounds": walls,
        "runs_own_s": statistics.median(sums),
        "runs_at_a_time": statistics.median(s / w for s, w in zip(sums, walls, strict=True)),
        "rounds": rounds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=int, default=3000, help="env steps per run")
    parser.add_argument("--episodes", type=int, default=5, help="test episodes per evaluation")
    parser.add_argument("--repeats", type=int, default=2, help="rounds over the configurations")
    parser.add_argument("--out", default="benchmarks/results/runner_scaling.json")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    rounds: dict[str, list[dict]] = {name: [] for name, *_ in CONFIGURATIONS}
    with tempfile.TemporaryDirectory() as tmp:
        for repeat in range(args.repeats):
            for name, backend, workers, seeds in CONFIGURATIONS:
                folder = Path(tmp) / f"{repeat}_{backend}_{workers}_{len(seeds)}"
                folder.mkdir()
                path = grid_file(folder, args.budget, args.episodes, seeds)
                result = run_grid(path, folder / "runs", backend, workers)
                rounds[name].append(result)
                print(f"round {repeat}: {name}: {result['wall_s']:.1f} s", flush=True)
    rows = [
        summary(name, backend, workers, seeds, rounds[name])
        for name, backend, workers, seeds in CONFIGURATIONS
    ]
    by_name = {row["configuration"]: row for row in rows}
    local, ray = by_name["local, 2 workers, 3 seeds"], by_name["ray, 2 workers, 3 seeds"]
    ray_extra = ray["wall_s"] - local["wall_s"]
    print("| configuration | runs | wall-clock s (rounds) | runs' own s | runs at a time |")
    print("| --- | --- | --- | --- | --- |")
    for row in rows:
        spread = " / ".join(f"{w:.1f}" for w in row["wall_s_rounds"])
        print(
            f"| {row['configuration']} | {row['runs']} | {row['wall_s']:.1f} ({spread}) "
            f"| {row['runs_own_s']:.1f} | {row['runs_at_a_time']:.2f} |"
        )
    print(
        f"Ray against local (2 workers, 3 seeds): {ray_extra:+.1f} s of wall-clock, "
        f"{ray_extra / ray['runs']:+.1f} s per run (ray.init and shutdown included)"
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "settings": vars(args),
                "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
                "configurations": rows,
                "ray_extra_wall_s": round(ray_extra, 2),
                "ray_extra_wall_s_per_run": round(ray_extra / ray["runs"], 2),
                "provenance": provenance(),
            },
            indent=2,
        )
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
