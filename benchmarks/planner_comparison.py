"""Planning around any goal-conditioned policy: each saved model alone, with the CEM
planner and with the graph planner, on the pointmass test task and on the random
long-horizon family (``ptp/PointmassUWall-Long-v0``, shortest path >= 8), all with the
wrapper's defaults.

Reads the JSON of ``pointmass_learning.py`` runs made with ``--save-dir`` (TDM, TD3+HER,
SAC+HER), loads the model of each chosen checkpoint and runs every evaluation on the same
model. The seen states (the graph's nodes, and what CEM keeps its sub-goals near) are
states drawn from the training task's start distribution (uniform over valid positions,
as the replay buffer's states are), since the checkpoints were saved without their
buffers. Steps to success are compared with the
shortest-path oracle's on the same start and goal; each planner's replanning latency is
given next to its compute floor (the time inside the value function). The JSON is
rewritten after every evaluation, and a rerun with the same ``--out`` keeps every cell it
holds (those of other seeds and budgets too) and runs only the missing ones (an
interrupted comparison resumes). ``--planner-kwargs`` (JSON, ``planner_parts.py``: the
arguments of each part, ``{"cem": {...}, "graph": {...}, "space": {...}, "follower":
{...}, "value": {...}, "failures": ...}``) sets the parts of every ``PlanningWrapper``
and is kept in the file's settings; a rerun with other settings needs another ``--out``.

    .venv/bin/python benchmarks/planner_comparison.py \\
        benchmarks/results/pointmass13_tdm_short.json --learner tdm_short --steps 40000 \\
        --out benchmarks/results/planner_comparison_tdm_40k.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from planner_parts import check_parts, planner_parts
from pointmass_learning import LEARNERS, SHORT_TAU, saved_runs, steps_ratio
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env

import gym_ptp  # noqa: F401  (registers the ids)
from gym_ptp import geometry
from gym_ptp.envs.pointmass import PointmassUWallEnv
from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.common.provenance import provenance
from sb3_ptp.planning import GraphPlanner

TASKS = {"test": "ptp/PointmassUWall-Test-v0", "long": "ptp/PointmassUWall-Long-v0"}
EVALUATIONS = ("alone", "cem", "cem_valid", "graph")
SEEN_STATES = 5000


def seen_states(seed: int, n: int = SEEN_STATES) -> dict[str, np.ndarray]:
    """States drawn from the training task's start distribution."""
    env = PointmassUWallEnv()
    env.reset(seed=seed)
    positions = env.sample_starts(n).astype(np.float32)
    return {"observation": positions, "achieved_goal": positions}


def make_policy(
    name: str, model: BaseAlgorithm, seed: int, planner_kwargs: dict[str, Any]
) -> tuple[Any, dict[str, Any]]:
    """The policy of evaluation ``name`` and the keyword arguments of its evaluation;
    ``planner_kwargs`` (``planner_parts.py``) set the parts of every ``PlanningWrapper``
    (the defaults when empty)."""
    if name == "alone":
        is_tdm = isinstance(model, TDM)
        return model, dict(tau_mode="fixed", tau=SHORT_TAU) if is_tdm else {}
    seen = seen_states(seed)
    if name == "cem":
        parts = planner_parts(model, planner_kwargs, "cem", seen_states=seen)
        return PlanningWrapper(model, seed=seed, **parts), {}
    if name == "cem_valid":
        parts = planner_parts(
            model, planner_kwargs, "cem", seen_states=seen, is_valid=geometry.is_valid_state
        )
        return PlanningWrapper(model, seed=seed, **parts), {}
    if name == "graph":
        started = time.perf_counter()
        parts = planner_parts(model, planner_kwargs, "graph", seen_states=seen)
        planner = PlanningWrapper(model, seed=seed, **parts)
        planner.graph_build_seconds = time.perf_counter() - started
        return planner, {}
    raise ValueError(f"unknown evaluation {name!r}; choose from {EVALUATIONS}")


def evaluate(
    name: str,
    model: BaseAlgorithm,
    task: str,
    episodes: int,
    seed: int,
    env_kwargs: dict,
    planner_kwargs: dict[str, Any],
) -> dict:
    """Scores of one evaluation of one model on one task (per-episode lists left out)."""
    env_seed = {"test": 10_000, "long": 20_000}[task] + seed
    env = make_vec_env(TASKS[task], n_envs=1, seed=env_seed, env_kwargs=env_kwargs)
    policy, kwargs = make_policy(name, model, seed, planner_kwargs)
    started = time.perf_counter()
    scores = evaluate_goal_policy(policy, env, episodes, seed=env_seed, **kwargs)
    result: dict[str, Any] = {
        "eval_wall_s": round(time.perf_counter() - started, 1),
        "steps_to_success_over_oracle": steps_ratio(scores),
        **{key: value for key, value in scores.items() if not isinstance(value, list)},
    }
    if isinstance(policy, PlanningWrapper):
        stats = policy.stats
        result["plans"] = stats.plans
        result["plan_ms"] = 1000 * stats.seconds / stats.plans
        result["plan_value_ms"] = 1000 * stats.value_seconds / stats.plans
        result["mean_subgoals"] = stats.subgoals / stats.plans
        result["direct_plan_fraction"] = stats.direct / stats.plans
        if isinstance(policy.planner, GraphPlanner):
            graph = policy.planner.graph
            result["graph_nodes"] = graph.n_nodes
            result["graph_bytes"] = graph.nbytes
            result["graph_build_s"] = round(policy.graph_build_seconds, 2)
    env.close()
    return result


def finished_points(
    out: Path, learner: str, planner_kwargs: dict[str, Any]
) -> dict[tuple[int, int], dict[str, Any]]:
    """The checkpoints (model and finished evaluations) an earlier run with the same
    ``--out`` holds, by (seed, env steps).

    :raises SystemExit: if that file holds another learner's results, or results of
        other planner settings
    """
    if not out.exists():
        return {}
    earlier = json.loads(out.read_text())
    if earlier["settings"]["learner"] != learner:
        raise SystemExit(f"{out} holds {earlier['settings']['learner']} results, not {learner}")
    earlier_kwargs = earlier["settings"].get("planner_kwargs") or {}
    if earlier_kwargs != planner_kwargs:
        raise SystemExit(
            f"{out} holds results of planner settings {earlier_kwargs}, not {planner_kwargs}: "
            "use another --out"
        )
    return {
        (run["seed"], point["env_steps"]): point
        for run in earlier["runs"]
        for point in run["checkpoints"]
    }


def write_points(
    out: Path, settings: dict[str, Any], learner: str, points: dict[tuple[int, int], dict]
) -> None:
    """Write every checkpoint's results, the earlier run's included, grouped by seed."""
    runs: dict[int, dict[str, Any]] = {}
    for (seed, _), point in sorted(points.items()):
        runs.setdefault(seed, {"learner": learner, "seed": seed, "checkpoints": []})
        runs[seed]["checkpoints"].append(point)
    out.write_text(
        json.dumps(
            {
                "settings": settings,
                "runs": list(runs.values()),
                "provenance": provenance(),
            },
            indent=2,
        )
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="pointmass_learning.py JSON files")
    parser.add_argument("--learner", required=True, choices=list(LEARNERS))
    parser.add_argument("--steps", type=int, nargs="+", required=True)
    parser.add_argument("--seeds", type=int, nargs="*", help="default: every seed found")
    parser.add_argument("--evaluations", nargs="+", default=list(EVALUATIONS))
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument(
        "--planner-kwargs",
        type=json.loads,
        default={},
        help="JSON arguments of every PlanningWrapper's parts (planner_parts.py), e.g. "
        '\'{"value": {"reach": 0.5}}\'',
    )
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    unknown = set(args.evaluations) - set(EVALUATIONS)
    if unknown:
        parser.error(f"unknown evaluations {sorted(unknown)}; choose from {EVALUATIONS}")
    try:
        check_parts(args.planner_kwargs)
    except ValueError as error:
        parser.error(str(error))
    th.set_num_threads(args.threads)
    try:
        records, settings = saved_runs(args.runs, args.learner, args.seeds)
    except ValueError as error:
        parser.error(str(error))
    args.env_kwargs = settings["env_kwargs"]
    out = Path(args.out)
    # kept, also those not rerun now
    points = finished_points(out, args.learner, args.planner_kwargs)
    out.parent.mkdir(parents=True, exist_ok=True)
    for record in records:
        seed = record["seed"]
        env = make_vec_env("ptp/PointmassUWall-v0", n_envs=1, seed=seed, env_kwargs=args.env_kwargs)
        model = LEARNERS[args.learner].build(env, seed)
        for point in record["checkpoints"]:
            if point["env_steps"] not in args.steps:
                continue
            key = (seed, point["env_steps"])
            new = points.setdefault(key, {"env_steps": point["env_steps"]})
            if new.get("model", point["model"]) != point["model"]:
                raise SystemExit(
                    f"{out} holds seed {seed} at {key[1]} steps for {new['model']}, "
                    f"not {point['model']}: use another --out"
                )
            new["model"] = point["model"]
            model.set_parameters(point["model"], exact_match=True)
            for task in args.tasks:
                for name in args.evaluations:
                    if f"{task}/{name}" in new:
                        continue
                    new[f"{task}/{name}"] = evaluate(
                        name,
                        model,
                        task,
                        args.episodes,
                        seed,
                        args.env_kwargs,
                        args.planner_kwargs,
                    )
                    print(
                        json.dumps(
                            {
                                "seed": seed,
                                "steps": point["env_steps"],
                                "task": task,
                                "evaluation": name,
                                **new[f"{task}/{name}"],
                            }
                        ),
                        flush=True,
                    )
                    write_points(out, vars(args), args.learner, points)


if __name__ == "__main__":
    main()
