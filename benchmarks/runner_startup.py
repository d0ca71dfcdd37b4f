"""The experiment runner's start-up: wall-clock seconds of ``python -m sb3_ptp.experiments
list`` (which trains nothing: start-up is all it does) and of ``import sb3_ptp``, in one
or more checkouts (to compare a change with the commit before it), each command
``--repeats`` times, alternating between the checkouts.

    git worktree add /tmp/before HEAD~1
    .venv/bin/python benchmarks/runner_startup.py --checkouts /tmp/before . \\
        --out benchmarks/results/runner_startup.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from sb3_ptp.common.provenance import provenance

COMMANDS = {
    "experiments list": ["-m", "sb3_ptp.experiments", "list"],
    "import sb3_ptp": ["-c", "import sb3_ptp"],
}


def commit_of(checkout: Path) -> str:
    done = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=checkout, capture_output=True, text=True
    )
    return done.stdout.strip()


def seconds(checkout: Path, arguments: list[str]) -> float:
    """Wall-clock seconds of this Python running ``arguments`` from ``checkout``'s code."""
    env = {**os.environ, "PYTHONPATH": str(checkout.resolve())}
    started = time.perf_counter()
    subprocess.run(
        [sys.executable, *arguments], cwd=checkout, env=env, check=True, capture_output=True
    )
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkouts", nargs="+", default=["."])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default="benchmarks/results/runner_startup.json")
    args = parser.parse_args()
    checkouts = [Path(path) for path in args.checkouts]
    walls: dict[tuple[str, str], list[float]] = {}
    for _ in range(args.repeats):
        for checkout in checkouts:
            for name, arguments in COMMANDS.items():
                walls.setdefault((str(checkout), name), []).append(seconds(checkout, arguments))
    rows = [
        {
            "checkout": checkout,
            "commit": commit_of(Path(checkout)),
            "command": name,
            "median_s": round(statistics.median(times), 2),
            "wall_s": [round(t, 2) for t in times],
        }
        for (checkout, name), times in walls.items()
    ]
    result = {"repeats": args.repeats, "rows": rows, "provenance": provenance()}
    Path(args.out).write_text(json.dumps(result, indent=2))
    for row in rows:
        print(row["commit"], row["command"], row["median_s"], "s")


if __name__ == "__main__":
    main()
