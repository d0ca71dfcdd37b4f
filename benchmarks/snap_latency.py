"""What moving CEM's sub-goals onto seen states (``snap_to_seen``) costs per plan.

Loads a saved model of a ``pointmass_learning.py`` run (``--save-dir``), plans
``--plans`` times from the test task's first start with CEM at the wrapper's defaults,
without moving, moving through the cell indexes, and moving by comparing every candidate
with every seen state (the plain path), alternating the three for ``--rounds`` rounds in
one process so that load from other processes hits all alike. Seen states as in
``planner_comparison.py``. Prints the mean plan time and the time inside the value, and
writes JSON.

    .venv/bin/python benchmarks/snap_latency.py benchmarks/results/pointmass21_sac_her.json \\
        --learner sac_her --seed 0 --steps 40000 --out benchmarks/results/snap_latency.json
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from planner_comparison import seen_states
from pointmass_learning import LEARNERS, saved_runs
from stable_baselines3.common.env_util import make_vec_env

import gym_ptp  # noqa: F401  (registers the ids)
from sb3_ptp import PlanningWrapper

#: name -> (snap_to_seen, use the cell indexes)
SETTINGS = {"no snap": (False, True), "snap, cells": (True, True), "snap, all pairs": (True, False)}


def time_plans(
    model: Any,
    observation: dict[str, np.ndarray],
    seen: dict[str, np.ndarray],
    seed: int,
    snap: bool,
    cells: bool,
    plans: int,
) -> dict[str, float]:
    """Mean milliseconds per plan and inside the value over ``plans`` plans from
    ``observation``."""
    planner = PlanningWrapper(model, seen_states=seen, snap_to_seen=snap, seed=seed)
    if not cells:
        planner.support.cell_indexes = []  # the plain path the cells agree with
    made = [planner.plan_by_steps(observation) for _ in range(plans)]
    return {
        "plan_ms": 1000 * sum(plan.seconds for plan in made) / plans,
        "value_ms": 1000 * sum(plan.value_seconds for plan in made) / plans,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="pointmass_learning.py JSON files")
    parser.add_argument("--learner", required=True, choices=list(LEARNERS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, required=True)
    parser.add_argument("--plans", type=int, default=10)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    records, settings = saved_runs(args.runs, args.learner, [args.seed])
    point = next((p for p in records[0]["checkpoints"] if p["env_steps"] == args.steps), None)
    if point is None or "model" not in point:
        parser.error(f"no saved model of seed {args.seed} at {args.steps} steps in {args.runs}")
    env = make_vec_env(
        "ptp/PointmassUWall-v0", n_envs=1, seed=args.seed, env_kwargs=settings["env_kwargs"]
    )
    model = LEARNERS[args.learner].build(env, args.seed)
    model.set_parameters(point["model"], exact_match=True)
    test_env = gym.make("ptp/PointmassUWall-Test-v0")
    observation, _ = test_env.reset(seed=args.seed)
    test_env.close()
    seen = seen_states(args.seed)
    rounds: list[dict[str, dict[str, float]]] = []
    for _ in range(args.rounds):
        timing = {}
        for name, (snap, cells) in SETTINGS.items():
            timing[name] = time_plans(model, observation, seen, args.seed, snap, cells, args.plans)
            print(
                f"{name:16s} plan {timing[name]['plan_ms']:6.0f} ms, "
                f"value {timing[name]['value_ms']:6.0f} ms",
                flush=True,
            )
        rounds.append(timing)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    result = {"settings": vars(args), "machine": platform.processor(), "rounds": rounds}
    out.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
