"""Milliseconds per MPC replanning with the ensemble's two propagations, side by side.

``RandomShootingMPC`` on ``DynamicsEnsemble`` at the experiment runner's settings (5
members of [200, 200], 1000 sequences, horizon 15; untrained: timing does not depend on
the weights), one pointmass state per plan. ``sampled`` and ``mean`` are timed
alternately in one process, so load from other processes hits both alike. Prints a table
and writes JSON.

    .venv/bin/python benchmarks/mpc_latency.py --repeats 20 --rounds 5 --threads 1
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_ptp.common.provenance import provenance
from sb3_ptp.mpc import DynamicsConfig, DynamicsEnsemble, RandomShootingMPC
from sb3_ptp.mpc.mpc import PROPAGATIONS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20, help="timed plans per round")
    parser.add_argument("--rounds", type=int, default=5, help="alternations of the two")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--models", type=int, default=5)
    parser.add_argument("--sequences", type=int, default=1000)
    parser.add_argument("--horizon", type=int, default=15)
    parser.add_argument("--out", default="benchmarks/results/mpc_latency.json")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    th.manual_seed(0)
    dynamics = DynamicsEnsemble(DynamicsConfig(2, 2, n_models=args.models))
    space = spaces.Box(-1.0, 1.0, (2,), np.float32)
    planners = {
        name: RandomShootingMPC(
            dynamics, space, args.horizon, args.sequences, propagation=name, seed=0
        )
        for name in PROPAGATIONS
    }
    state, goal = np.array([[-3.0, 3.0]], np.float32), np.array([[3.0, 3.0]], np.float32)
    ms: dict[str, list[float]] = {name: [] for name in PROPAGATIONS}
    for planner in planners.values():
        planner.plan(state, goal)  # warm-up
    for _ in range(args.rounds):
        for name, planner in planners.items():
            start = time.perf_counter()
            for _ in range(args.repeats):
                planner.plan(state, goal)
            ms[name].append(1000 * (time.perf_counter() - start) / args.repeats)
    ratios = [m / s for m, s in zip(ms["mean"], ms["sampled"], strict=True)]
    result = {
        "settings": vars(args),
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "torch": th.__version__,
        },
        "ms_per_plan": {
            name: {"median": float(np.median(v)), "rounds": v} for name, v in ms.items()
        },
        "mean_over_sampled": {
            "median": float(np.median(ratios)),
            "min": min(ratios),
            "max": max(ratios),
        },
    }
    print("| propagation | ms per plan (median of rounds) | rounds |")
    print("| --- | --- | --- |")
    for name, values in ms.items():
        print(f"| {name} | {np.median(values):.1f} | {' / '.join(f'{v:.1f}' for v in values)} |")
    print(f"mean / sampled: {np.median(ratios):.2f}x (rounds {min(ratios):.2f}-{max(ratios):.2f})")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    result["provenance"] = provenance()
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
