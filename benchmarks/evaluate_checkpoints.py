"""Evaluate saved checkpoints of a learning benchmark again, e.g. with other planner settings.

Reads the JSON of ``pointmass_learning.py`` / ``sawyer_learning.py`` runs made with
``--save-dir``, loads the model of each chosen checkpoint into a freshly built learner
(``set_parameters``) and runs the given evaluations on the test task (``--task train``:
on the training distribution instead), exactly as the
learning benchmark would have (with the checkpoint's replay buffer where it was kept, the
latest one; with ``--buffer-prefix``, a checkpoint whose buffer was not kept gets the first
transitions of a later checkpoint's buffer, the very states it had seen). Writes JSON in
the same format (with the training wall-clock of the original run), so
``learning_table.py`` reads it.

    .venv/bin/python benchmarks/evaluate_checkpoints.py \\
        benchmarks/results/pointmass_learning_100k_tdm_short.json --learner tdm_short \\
        --steps 40000 --evaluations planning_tdm_valid_adaptive \\
        --out benchmarks/results/pointmass_planning_adaptive.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

import torch as th
from pointmass_learning import (
    POINTMASS,
    Suite,
    buffer_path,
    evaluate,
    load_saved_buffer,
    make_envs,
    mismatched_settings,
    saved_runs,
)
from sawyer_learning import SAWYER
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_ptp.common.provenance import provenance

SUITES = {"pointmass": POINTMASS, "sawyer": SAWYER}


def cut_buffer(model: BaseAlgorithm, env_steps: int) -> None:
    """Keep only the first ``env_steps`` transitions of ``model``'s loaded replay buffer:
    the buffer a checkpoint at ``env_steps`` had, when the buffer has never wrapped (an
    episode running across the cut is left unfinished, as it was then: a
    ``HerReplayBuffer`` gives unfinished episodes length 0).

    :raises ValueError: if the buffer wrapped or holds fewer transitions
    """
    buffer = model.replay_buffer
    rows = env_steps // buffer.n_envs
    if buffer.full or rows * buffer.n_envs != env_steps or rows > buffer.pos:
        raise ValueError(
            f"the saved buffer ({buffer.pos} rows of {buffer.n_envs} envs, full={buffer.full}) "
            f"does not hold the first {env_steps} transitions unwrapped"
        )
    if hasattr(buffer, "ep_length"):  # HerReplayBuffer: every episode ending after the cut
        buffer.ep_length[buffer.ep_start + buffer.ep_length > rows] = 0
    buffer.pos = rows


def later_buffer(record: dict[str, Any], learner: str, seed: int, env_steps: int) -> Path | None:
    """The saved buffer of the first checkpoint of ``record`` after ``env_steps``."""
    for point in sorted(record["checkpoints"], key=lambda point: point["env_steps"]):
        if point["env_steps"] > env_steps and "model" in point:
            path = buffer_path(str(Path(point["model"]).parent), learner, seed, point["env_steps"])
            if path.exists():
                return path
    return None


def main(
    suites: dict[str, Suite] = SUITES,
    argv: list[str] | None = None,
    settings: dict[str, Any] | None = None,
    checked: tuple[str, ...] = (),
) -> None:
    """Parse ``argv`` (default: the command line) and evaluate the checkpoints of a run
    of one of ``suites``; ``settings`` go into the JSON, and runs that recorded other
    values of the ``checked`` ones are refused."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="learning-benchmark JSON files")
    parser.add_argument("--suite", default=next(iter(suites)), choices=list(suites))
    parser.add_argument("--learner", required=True)
    parser.add_argument("--steps", type=int, nargs="+", required=True)
    parser.add_argument("--seeds", type=int, nargs="*", help="default: every seed found")
    parser.add_argument("--evaluations", nargs="+", required=True)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument(
        "--buffer-prefix",
        action="store_true",
        help="a checkpoint without its own buffer gets the first transitions of a later "
        "checkpoint's buffer (exact while that buffer never wrapped)",
    )
    parser.add_argument(
        "--task",
        default="test",
        choices=["test", "train"],
        help="evaluate on the suite's test task or on its training distribution (whether "
        "a learner reaches the goals it trained on at all)",
    )
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    suite = suites[args.suite]
    if args.task == "train":
        suite = dataclasses.replace(suite, test_id=suite.train_id)
    if args.learner not in suite.learners:
        parser.error(f"unknown learner {args.learner!r}; choose from {list(suite.learners)}")
    allowed = suite.learners[args.learner].evaluations
    if set(args.evaluations) - set(allowed):
        parser.error(f"the evaluations of {args.learner!r} are {allowed}")
    th.set_num_threads(args.threads)
    try:
        records, recorded = saved_runs(args.runs, args.learner, args.seeds)
    except ValueError as error:
        parser.error(str(error))
    settings = {**recorded, **vars(args), **(settings or {})}
    if why := mismatched_settings(recorded, settings, checked, " ".join(args.runs)):
        parser.error(why)
    results: dict[str, Any] = {"settings": settings, "runs": [], "provenance": provenance()}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for record in records:
        seed = record["seed"]
        env, eval_env = make_envs(suite, seed, recorded["env_kwargs"])
        model = suite.learners[args.learner].build(env, seed)
        results["runs"].append({"learner": args.learner, "seed": seed, "checkpoints": []})
        for point in record["checkpoints"]:
            if point["env_steps"] not in args.steps:
                continue
            if "model" not in point:
                raise SystemExit(f"{point['env_steps']} steps of seed {seed}: no saved model")
            model.set_parameters(point["model"], exact_match=True)
            saved_buffer = buffer_path(
                str(Path(point["model"]).parent), args.learner, seed, point["env_steps"]
            )
            new = {key: point[key] for key in ("env_steps", "train_wall_s", "model")}
            if saved_buffer.exists():  # kept for the latest checkpoint (graph nodes)
                load_saved_buffer(model, env, saved_buffer)
            elif args.buffer_prefix:
                later = later_buffer(record, args.learner, seed, point["env_steps"])
                if later is not None:
                    load_saved_buffer(model, env, later)
                    cut_buffer(model, point["env_steps"])
                    new["buffer"] = f"first {point['env_steps']} transitions of {later}"
            for name in args.evaluations:
                new[name] = evaluate(suite, name, model, eval_env, args.episodes, seed)
            results["runs"][-1]["checkpoints"].append(new)
            print(json.dumps({"learner": args.learner, "seed": seed, **new}), flush=True)
            out.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
