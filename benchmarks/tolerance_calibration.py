"""How the TDM's step-count tolerances are set, on the tuning set (the pointmass test
task): from the seen states' spread (the default, ``spread_tolerances``), from the
agent's seen moves (``move_tolerances``), from the TDM's error floor
(``calibrated_tolerances``) or the fixed pointmass figures (0.2, 1.0), around
small TDMs made by ``scripts/make_planner_fixture.py``, for the ``"cem"`` and ``"graph"``
presets.

    OMP_NUM_THREADS=1 .venv/bin/python scripts/make_planner_fixture.py \\
        --steps 20000 --net 64 --out outputs/fixtures/tdm_20k_64
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/tolerance_calibration.py \\
        --model tests/fixtures outputs/fixtures/tdm_20k_64 \\
        --out benchmarks/results/tolerance_calibration.json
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

import gym_ptp  # noqa: F401  (registers the envs)
from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.common.provenance import provenance
from sb3_ptp.planning import (
    SubgoalSpace,
    TDMValue,
    calibrated_tolerances,
    move_tolerances,
    spread_tolerances,
)
from sb3_ptp.planning.values import UNCALIBRATED_TOLERANCES

TEST_ID = "ptp/PointmassUWall-Test-v0"
#: the seed of the test task's episodes (and of their env)
EVAL_SEED = 1000
CALIBRATIONS = ("spread", "moves", "floor", "fixed_pointmass")
RESULT = Path(__file__).parent / "results" / "tolerance_calibration.json"
#: the table's name in docs/planning.md (:mod:`doc_tables`)
TABLE = "tolerance_calibration"


def load_fixture(folder: Path) -> tuple[TDM, dict[str, np.ndarray]]:
    """The TDM and the seen states of a folder made by ``scripts/make_planner_fixture.py``."""
    model = TDM.load(folder / "planner_tdm.zip", device="cpu")
    return model, dict(np.load(folder / "planner_tdm_seen.npz"))


def tolerances(name: str, model: TDM, seen: dict[str, np.ndarray]) -> tuple[float, float]:
    if name == "spread":
        return spread_tolerances(TDMValue(model), seen)
    if name == "moves":
        return move_tolerances(TDMValue(model), seen)
    if name == "floor":
        return calibrated_tolerances(model, seen)
    return UNCALIBRATED_TOLERANCES


def planned_row(
    model: TDM,
    preset: str,
    parts: dict,
    env,
    episodes: int,
    eval_seed: int,
    tolerances: tuple[float, float],
    seed: int,
) -> dict:
    """One cell: ``PlanningWrapper(model, **parts)`` (the parts of ``preset``) with the
    given ``(tolerance, reach)`` on ``episodes`` episodes of ``env``, as a row of the
    result file (printed too)."""
    started = time.perf_counter()
    tolerance, reach = tolerances
    planner = PlanningWrapper(
        model, value=TDMValue(model, tolerance=tolerance, reach=reach), seed=seed, **parts
    )
    scores = evaluate_goal_policy(planner, env, episodes, seed=eval_seed)
    row = {
        "tolerance": tolerance,
        "reach": reach,
        "preset": preset,
        "seed": seed,
        "success": scores["success_rate"],
        "wall_s": round(time.perf_counter() - started, 1),
    }
    print(json.dumps(row), flush=True)
    return row


def row_key(row: dict) -> tuple:
    return (row["model"], row.get("calibration"), row["preset"], row.get("seed"))


def merged(path: Path, rows: list[dict], episodes: int) -> dict:
    """The result file at ``path`` with ``rows`` in place of its rows of the same model,
    calibration, preset and seed (a rerun of some cells keeps the others); each row
    records the commit it was measured at."""
    result = provenance()
    for row in rows:
        row["commit"] = result["commit"]
    kept = []
    if path.exists():
        old = json.loads(path.read_text())
        if old["episodes"] != episodes:
            raise SystemExit(f"{path} holds {old['episodes']}-episode rows: rerun them all")
        new = {row_key(row) for row in rows}
        for row in old["rows"]:
            if row_key(row) not in new:
                kept.append({"commit": old["provenance"]["commit"], **row})
    return {"episodes": episodes, "rows": kept + rows, "provenance": result}


def table_rows(result: dict) -> list[str]:
    """Per model and calibration: the tolerances, and each preset's success per seed with
    the commit it was measured at."""
    rows, file_commit = result["rows"], result["provenance"]["commit"]
    seeds = sorted({row["seed"] for row in rows if "seed" in row})
    presets = sorted({row["preset"] for row in rows if row["preset"] != "alone"})
    header = " | ".join(f"{p}, seeds {' / '.join(map(str, seeds))}" for p in presets)
    lines = [
        f"| model | tolerances | tolerance, reach | {header} |",
        "| --- | --- | --- | " + " | ".join("---" for _ in presets) + " |",
    ]
    for model in dict.fromkeys(row["model"] for row in rows):
        alone = next(r for r in rows if r["model"] == model and r["preset"] == "alone")
        lines.append(
            f"| {model} | the TDM alone: {100 * alone['success']:.0f}% | | "
            + " | ".join("" for _ in presets)
            + " |"
        )
        for calibration in CALIBRATIONS:
            cells = [r for r in rows if r["model"] == model and r.get("calibration") == calibration]
            if not cells:
                continue
            successes = []
            for preset in presets:
                runs = sorted((r for r in cells if r["preset"] == preset), key=lambda r: r["seed"])
                measured = " / ".join(f"{100 * r['success']:.0f}" for r in runs)
                commits = sorted(
                    {(r.get("commit") or file_commit or "no commit")[:7] for r in runs}
                )
                successes.append(f"{measured}% ({', '.join(commits)})" if runs else "not run")
            lines.append(
                f"| {model} | {calibration} "
                f"| {cells[0]['tolerance']:.3f}, {cells[0]['reach']:.3f} | "
                + " | ".join(successes)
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
    parser.add_argument("--presets", nargs="+", default=["cem", "graph"])
    parser.add_argument("--calibrations", nargs="+", default=list(CALIBRATIONS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--out", default=str(RESULT))
    args = parser.parse_args()
    th.set_num_threads(1)
    rows = []
    for folder in map(Path, args.model):
        model, seen = load_fixture(folder)
        env = make_vec_env(TEST_ID, n_envs=1, seed=EVAL_SEED)
        alone = evaluate_goal_policy(
            model, env, args.episodes, tau_mode="fixed", tau=25, seed=EVAL_SEED
        )
        rows.append({"model": str(folder), "preset": "alone", "success": alone["success_rate"]})
        for calibration in args.calibrations:
            tolerance, reach = tolerances(calibration, model, seen)
            for preset in args.presets:
                for seed in args.seeds:
                    parts = dict(planner=preset, space=SubgoalSpace(seen_states=seen))
                    row = planned_row(
                        model,
                        preset,
                        parts,
                        env,
                        args.episodes,
                        EVAL_SEED,
                        (tolerance, reach),
                        seed,
                    )
                    rows.append({"model": str(folder), "calibration": calibration, **row})
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(merged(out, rows, args.episodes), indent=2))


if __name__ == "__main__":
    main()
