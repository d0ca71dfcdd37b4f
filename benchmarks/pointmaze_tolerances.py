"""The TDM's step-count tolerances on the tuning set's PointMaze (Gymnasium-Robotics
``PointMaze_UMaze-v3``, the long way round the U): the same comparison as
``tolerance_calibration.py`` (from the seen states' spread, the default; from the seen
moves; from the TDM's error floor; the fixed pointmass figures), around the TDM that
``pointmaze_planning.py`` trains and saves with its replay buffer.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/pointmaze_planning.py --steps 50000 \\
        --episodes 50 --seed 0 --save-dir outputs/pointmaze \\
        --out benchmarks/results/pointmaze_planning_moves_seed0.json
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/pointmaze_tolerances.py --seed 0 \\
        --cem-calibrations spread moves
    .venv/bin/python benchmarks/doc_tables.py   # docs/planning.md's table
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch as th
from doc_tables import DocTable
from pointmaze_planning import SHORT_TAU, evaluation_parts, make_env
from tolerance_calibration import CALIBRATIONS, merged, planned_row, table_rows, tolerances

from sb3_ptp import TDM
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.planning import replay_buffer_states

RESULT = Path(__file__).parent / "results" / "pointmaze_tolerances.json"
#: the table's name in docs/planning.md (:mod:`doc_tables`)
TABLE = "pointmaze_tolerances"
DOC_TABLES = [
    DocTable(TABLE, "docs/planning.md", lambda: table_rows(json.loads(RESULT.read_text())))
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="the saved TDM's seed")
    parser.add_argument("--save-dir", default="outputs/pointmaze")
    parser.add_argument("--presets", nargs="+", default=["cem", "graph"])
    parser.add_argument("--planner-seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--calibrations", nargs="+", default=list(CALIBRATIONS))
    parser.add_argument(
        "--cem-calibrations",
        nargs="+",
        default=list(CALIBRATIONS),
        help="the calibrations CEM runs with (about 7 minutes each here)",
    )
    args = parser.parse_args()
    th.set_num_threads(1)
    save = Path(args.save_dir)
    env = make_env(long=False, seed=args.seed)
    model = TDM.load(save / f"tdm_seed{args.seed}.zip", env=env, device="cpu")
    model.load_replay_buffer(save / f"buffer{args.seed}.pkl")
    seen = replay_buffer_states(model)
    name = f"PointMaze_UMaze TDM seed {args.seed}"
    eval_seed = 10_000 + args.seed
    long_env = make_env(long=True, seed=eval_seed)
    alone = evaluate_goal_policy(
        model, long_env, args.episodes, tau_mode="fixed", tau=SHORT_TAU, seed=eval_seed
    )
    rows = [{"model": name, "preset": "alone", "success": alone["success_rate"]}]
    for calibration in args.calibrations:
        tolerance, reach = tolerances(calibration, model, seen)
        for preset in args.presets:
            if preset == "cem" and calibration not in args.cem_calibrations:
                continue
            for seed in args.planner_seeds:
                row = planned_row(
                    model,
                    preset,
                    evaluation_parts(preset),
                    long_env,
                    args.episodes,
                    eval_seed,
                    (tolerance, reach),
                    seed,
                )
                rows.append({"model": name, "calibration": calibration, **row})
    RESULT.write_text(json.dumps(merged(RESULT, rows, args.episodes), indent=2))


if __name__ == "__main__":
    main()
