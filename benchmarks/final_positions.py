"""Where the test episodes of a runner grid end on the pointmass, per evaluation, on
each run's last checkpoint: inside the U under the bar, below the U, beside an arm, or
above the bar next to the goal. It traces why a method fails the test task (start inside
the U, goal above the bar; docs/results.md, claim 2), which the CSVs' mean final
distance cannot tell. With ``--true-dynamics-horizons`` it also runs random-shooting MPC
with the U-wall's own motion in the learned model's place, to tell the objective's
failure from the model's.

    MUJOCO_GL=egl .venv/bin/python benchmarks/final_positions.py \\
        outputs/runs_fig1 pointmass_fig1 --evaluations mpc mf_tdm_short planning_tdm_valid \\
        --true-dynamics-horizons 15 50 \\
        --out benchmarks/results/pointmass_fig1_final_positions.json

Each evaluation runs as the runner ran it (same policy, same test seeds, the same number
of episodes unless ``--episodes``), so its success rate is the CSV's at that checkpoint.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from gym_ptp import geometry
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.common.provenance import provenance
from sb3_ptp.experiments.latent import make_env
from sb3_ptp.experiments.registry import ENVS, EVALUATIONS
from sb3_ptp.experiments.runner import TEST_SEED_OFFSET, load_checkpoint
from sb3_ptp.mpc import DynamicsConfig, DynamicsEnsemble, RandomShootingMPC

ENV_ID = "ptp/PointmassUWall-v0"
ENV_DIR = ENV_ID.replace("/", "_")
#: The regions of the point's free space (SPEC.md: arms x in [-3, -1] and [1, 3] for
#: y in [-3, 2], bar x in [-3, 3] for y in [0, 2] are forbidden to its centre).
REGIONS = ("under the bar", "below the U", "beside an arm", "above the bar")
EDGE = 1e-3  # positions are float32: a point resting on a wall's boundary is within this


def region(position: np.ndarray) -> str:
    """Which part of the free space a point's centre is in (a point against a wall is
    on the wall's boundary: x = +-1 is inside the U, against an arm's inner side)."""
    x, y = float(position[0]), float(position[1])
    if y >= 2.0 - EDGE:
        return "above the bar"
    if y <= -3.0 + EDGE:
        return "below the U"
    if abs(x) <= 1.0 + EDGE:
        return "under the bar"
    return "beside an arm"


def ends_row(run: str, env_steps: int, evaluation: str, scores: dict[str, Any]) -> dict:
    """The JSON row of one evaluation's episodes (printed as a line too)."""
    ends = Counter(region(end) for end in scores["ends"])
    print(
        f"{run} {evaluation}: success {scores['success_rate']:.0%}, final distance "
        f"{scores['final_distance']:.2f}, ends "
        + ", ".join(f"{place} {ends[place]}" for place in REGIONS)
    )
    return {
        "run": run,
        "env_steps": env_steps,
        "evaluation": evaluation,
        "n_episodes": scores["n_episodes"],
        "success_final": scores["success_rate"],
        "final_distance": scores["final_distance"],
        "ends": {place: ends[place] for place in REGIONS},
        "end_positions": [end.round(3).tolist() for end in scores["ends"]],
    }


def trace(run: Path, evaluations: list[str] | None, episodes: int | None) -> list[dict]:
    """One row per evaluation of the run, on its last checkpoint."""
    checkpoint = load_checkpoint(run)
    if checkpoint is None:
        raise FileNotFoundError(f"{run}: its last checkpoint's model or buffer was not kept")
    spec, model = checkpoint.spec, checkpoint.model
    suite = ENVS[spec.env_id]
    seed = TEST_SEED_OFFSET + spec.seed
    env = make_env(spec, suite.test_id, None, seed=seed)  # one test env, as the runner's
    rows = []
    for name in [e for e in spec.evaluations if evaluations is None or e in evaluations]:
        policy, kwargs = EVALUATIONS[name].policy(model, suite, spec.planner, seed, None)
        scores = evaluate_goal_policy(policy, env, episodes or spec.episodes, seed=seed, **kwargs)
        rows.append(ends_row(spec.name, int(model.num_timesteps), name, scores))
    env.close()
    return rows


class UWallDynamics(DynamicsEnsemble):
    """The U-wall's own motion (:func:`gym_ptp.geometry.step`) in a learned model's
    place: MPC with it fails only where random shooting's objective does."""

    def __init__(self) -> None:
        super().__init__(DynamicsConfig(2, 2, n_models=1, net_arch=[]))

    def forward(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        pairs = zip(states.tolist(), actions.tolist())
        return th.tensor([geometry.step(*s, *a) for s, a in pairs], dtype=th.float32)

    sampled_forward = forward


def true_dynamics_rows(horizons: list[int], episodes: int, n_sequences: int) -> list[dict]:
    """Random-shooting MPC with the true dynamics on seed 0's test episodes, one row per
    planning horizon."""
    rows = []
    for horizon in horizons:
        env = make_vec_env(ENVS[ENV_ID].test_id, n_envs=1)
        mpc = RandomShootingMPC(
            UWallDynamics(), env.action_space, horizon=horizon, n_sequences=n_sequences, seed=0
        )
        scores = evaluate_goal_policy(mpc, env, episodes, seed=TEST_SEED_OFFSET)
        env.close()
        rows.append(ends_row("true dynamics", 0, f"mpc_horizon{horizon}", scores))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path, help="the runner's --root")
    parser.add_argument("experiment", help="the experiment's name, e.g. pointmass_fig1")
    parser.add_argument("--evaluations", nargs="+", help="default: every run's own")
    parser.add_argument("--episodes", type=int, help="default: the experiment's")
    parser.add_argument(
        "--true-dynamics-horizons",
        type=int,
        nargs="+",
        default=[],
        help="also run MPC with the true dynamics at these horizons (10 episodes each)",
    )
    parser.add_argument("--n-sequences", type=int, default=1000, help="of true-dynamics MPC")
    parser.add_argument("--out", type=Path, help="JSON file to write")
    args = parser.parse_args()
    runs = sorted((args.root / args.experiment).glob(f"*/{ENV_DIR}/seed*"))
    if not runs:
        raise SystemExit(f"no pointmass runs under {args.root / args.experiment}")
    rows = [row for run in runs for row in trace(run, args.evaluations, args.episodes)]
    rows += true_dynamics_rows(args.true_dynamics_horizons, 10, args.n_sequences)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps({"root": str(args.root), "rows": rows, "provenance": provenance()}, indent=1)
        )


if __name__ == "__main__":
    main()
