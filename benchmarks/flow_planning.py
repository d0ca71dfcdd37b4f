"""CEM's candidates through a flow of the seen states against the checks it replaces, on
the pointmass test task (tuning set): success, the flow's fit time and the milliseconds
per plan, around the small TDMs of ``scripts/make_planner_fixture.py``.

Each planner plans over the same seen states and episodes: ``cem`` (CEM over steps, the
seen-state check), ``cem_flow`` (its candidates the flow's images, the flow's own check),
``paper`` (the paper's K x T CEM, uniform over the box) and ``paper_flow``. One flow is
fit per model and shared by the ``*_flow`` planners; its fit is timed once.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/flow_planning.py \\
        --model tests/fixtures outputs/fixtures/tdm_20k_64   # benchmarks/results/flow_planning.json
    .venv/bin/python benchmarks/doc_tables.py   # docs/planning.md's table
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch as th
from doc_tables import DocTable
from stable_baselines3.common.env_util import make_vec_env
from tolerance_calibration import EVAL_SEED, TEST_ID, load_fixture

import gym_ptp  # noqa: F401  (registers the envs)
from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.common.provenance import provenance
from sb3_ptp.planning import SubgoalDensity, SubgoalSpace
from sb3_ptp.planning.density import fit_points

RESULT = Path(__file__).parent / "results" / "flow_planning.json"
#: ``name -> (preset, planned through the flow)``
PLANNERS = {
    "cem": ("cem", False),
    "cem_flow": ("cem", True),
    "paper": ("paper", False),
    "paper_flow": ("paper", True),
}
#: the table's name in docs/planning.md (:mod:`doc_tables`)
TABLE = "flow_planning"


def fitted_density(seen: dict[str, np.ndarray], seed: int) -> tuple[SubgoalDensity, dict]:
    """A density fit on the seen goals at its defaults, and what the fit took."""
    goals = fit_points(seen["achieved_goal"], np.random.default_rng(seed))
    density = SubgoalDensity()
    started = time.perf_counter()
    report = density.fit(goals, seed=seed)
    return density, {
        "fit_s": round(time.perf_counter() - started, 2),
        "fit_points": len(goals),
        "fit_steps": report.steps,
        "best_step": report.best_step,
        "validation_log_prob": round(max(report.validation_log_prob), 3),
    }


def planned_row(
    model: TDM,
    name: str,
    seen: dict[str, np.ndarray],
    density: SubgoalDensity,
    env,
    episodes: int,
    seed: int,
) -> dict:
    """One planner of :data:`PLANNERS` on ``episodes`` test episodes: success and the
    seconds per plan."""
    preset, through_flow = PLANNERS[name]
    space = SubgoalSpace(
        seen_states=seen,
        density=density if through_flow else None,
        keep_near_seen=False if through_flow else None,  # the flow's check in its place
    )
    planner = PlanningWrapper(model, planner=preset, space=space, seed=seed)
    started = time.perf_counter()
    scores = evaluate_goal_policy(planner, env, episodes, seed=EVAL_SEED)
    stats = planner.stats
    row = {
        "planner": name,
        "success": scores["success_rate"],
        "plans": stats.plans,
        "plan_ms": round(stats.ms_per_plan, 2),
        "value_ms": round(1000 * stats.per_plan(stats.value_seconds), 2),
        "wall_s": round(time.perf_counter() - started, 1),
    }
    print(json.dumps(row), flush=True)
    return row


def table_rows(result: dict) -> list[str]:
    """Per model: the flow's fit, and each planner's success and milliseconds per plan."""
    names = list(PLANNERS)
    lines = [
        "| model | flow fit | " + " | ".join(names) + " |",
        "| --- | --- | " + " | ".join("---" for _ in names) + " |",
    ]
    for model in result["models"]:
        cells = {row["planner"]: row for row in model["rows"]}
        fit = model["fit"]
        lines.append(
            f"| {model['model']} | {fit['fit_s']:.1f} s, {fit['fit_steps']} steps | "
            + " | ".join(
                f"{100 * cells[n]['success']:.0f}%, {cells[n]['plan_ms']:.0f} ms a plan"
                if n in cells
                else "not run"
                for n in names
            )
            + " |"
        )
    return lines


#: its table in docs/planning.md (:mod:`doc_tables`)
DOC_TABLES = [
    DocTable(TABLE, "docs/planning.md", lambda: table_rows(json.loads(RESULT.read_text())))
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", nargs="+", required=True, help="folders of fixtures")
    parser.add_argument("--planners", nargs="+", default=list(PLANNERS), choices=PLANNERS)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(RESULT))
    args = parser.parse_args()
    th.set_num_threads(1)
    models = []
    for folder in map(Path, args.model):
        model, seen = load_fixture(folder)
        density, fit = fitted_density(seen, args.seed)
        print(json.dumps({"model": str(folder), **fit}), flush=True)
        env = make_vec_env(TEST_ID, n_envs=1, seed=EVAL_SEED)
        rows = [
            planned_row(model, name, seen, density, env, args.episodes, args.seed)
            for name in args.planners
        ]
        models.append({"model": str(folder), "fit": fit, "rows": rows})
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    result = {"episodes": args.episodes, "models": models, "provenance": provenance()}
    out.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
