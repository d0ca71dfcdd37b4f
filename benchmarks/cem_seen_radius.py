"""Why CEM ties with the policy alone on the tuning-set maze: its seen-state radius.

``StepCEM`` rejects every sub-goal farther than the seen-state radius from every seen
state (``SeenStates``: twice the median spacing of the kept seen states), and a chain
counts only when all its sub-goals pass. On a maze buffer whose states crowd along slow
trajectories that radius is tiny, so CEM may find no valid chain and go straight. This
runs the ``"cem"`` preset on tuning-set far pairs (never the evaluation set) with the
default radius and with the radius set to the buffer's longest moves (the 99th
percentile of ``|next_achieved_goal - achieved_goal|``), and records per rule the radius,
the share of points drawn uniformly in the sub-goal bounds that pass, the success and
the share of plans that went straight. Prints and writes JSON.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/cem_seen_radius.py \\
        --maze PointMaze_Corridors --model tdm_max_tau_25 --task pair0 --task pair1 \\
        --episodes 2 --out benchmarks/results/cem_seen_radius.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch as th
from doc_tables import DocTable
from evaluation_set import (
    EVAL_SEED_OFFSET,
    load_protocol,
    make_env,
    model_class,
    planned,
    tasks,
)
from pointmaze_planning import register_pointmaze

from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.common.provenance import provenance
from sb3_ptp.planning import PlanningWrapper
from sb3_ptp.planning.support import SeenStates

RESULT = Path(__file__).parent / "results" / "cem_seen_radius.json"
#: the radius rules compared: the default, and the buffer's longest moves
RULES = ("default", "longest_moves")
#: points drawn uniformly in the sub-goal bounds to measure the share that passes
UNIFORM_POINTS = 20_000


def longest_moves(seen: dict[str, np.ndarray]) -> float:
    """The 99th percentile of the seen moves' lengths (goal units)."""
    moves = np.linalg.norm(seen["next_achieved_goal"] - seen["achieved_goal"], axis=1)
    return float(np.quantile(moves, 0.99))


def with_radius(policy: PlanningWrapper, seen: dict[str, np.ndarray], rule: str) -> float:
    """Set the bound space's seen-state check to ``rule``'s radius; returns the radius."""
    space = policy.space
    if rule == "longest_moves":
        space.support = SeenStates(seen["achieved_goal"], radius=longest_moves(seen), seed=0)
    assert space.support is not None, "the cem preset keeps sub-goals near seen states"
    return space.support.radius


def passing_share(policy: PlanningWrapper) -> float:
    """Share of points drawn uniformly in the space's bounds that its checks pass."""
    space = policy.space
    rng = np.random.default_rng(0)
    points = rng.uniform(space.low, space.high, size=(UNIFORM_POINTS, space.goal_dim))
    return float(space.validity(points).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maze", default="PointMaze_Corridors")
    parser.add_argument("--model", default="tdm_max_tau_25")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--task", action="append", default=None, help="default: pair0, pair1")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per task and rule")
    parser.add_argument("--work", default="outputs/tuning_set")
    parser.add_argument("--out", default=str(RESULT))
    args = parser.parse_args()
    th.set_num_threads(1)
    register_pointmaze()
    settings = load_protocol("tuning_set")["mazes"][args.maze]
    folder = Path(args.work) / args.maze / args.model / f"seed{args.seed}"
    seen = dict(np.load(folder / "seen.npz"))
    maze_tasks = tasks(args.maze, settings)
    rows = []
    for rule in RULES:
        for task in args.task or ["pair0", "pair1"]:
            pairs, _ = maze_tasks[task]
            env = make_env(args.maze, settings, EVAL_SEED_OFFSET + args.seed, pairs)
            model = model_class(args.model).load(folder / "final.zip", env=env, device="cpu")
            policy = planned(model, "cem", seen, settings, args.seed)
            radius = with_radius(policy, seen, rule)
            scores = evaluate_goal_policy(
                policy, env, args.episodes, seed=EVAL_SEED_OFFSET + args.seed
            )
            stats = policy.stats
            rows.append(
                {
                    "rule": rule,
                    "task": task,
                    "radius": radius,
                    "passing_share": passing_share(policy),
                    "episodes": args.episodes,
                    "success_rate": scores["success_rate"],
                    "plans": stats.plans,
                    "direct_plan_share": stats.direct_share,
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    result = {"settings": vars(args), "rows": rows, "provenance": provenance()}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))


def table_rows(result: dict) -> list[str]:
    """Per radius rule: the radius, the share of the bounds that passes, and over the
    tasks the episodes solved and the share of plans that went straight."""
    settings = result["settings"]
    lines = [
        f"| {settings['maze']}, {settings['model']} seed {settings['seed']} (tuning set), "
        "seen-state radius | radius | share of the bounds within it | episodes solved "
        "| plans that went straight |",
        "| --- | --- | --- | --- | --- |",
    ]
    labels = {"default": "default (2x the median spacing)", "longest_moves": "longest moves"}
    for rule in RULES:
        rows = [row for row in result["rows"] if row["rule"] == rule]
        solved = sum(round(row["success_rate"] * row["episodes"]) for row in rows)
        episodes = sum(row["episodes"] for row in rows)
        plans = sum(row["plans"] for row in rows)
        direct = sum(row["direct_plan_share"] * row["plans"] for row in rows)
        lines.append(
            f"| {labels[rule]} | {rows[0]['radius']:.3f} | {100 * rows[0]['passing_share']:.0f}% "
            f"| {solved} of {episodes} | {round(direct)} of {plans} |"
        )
    return lines


DOC_TABLES = [
    DocTable(
        "cem_seen_radius", "docs/planning.md", lambda: table_rows(json.loads(RESULT.read_text()))
    )
]


if __name__ == "__main__":
    main()
