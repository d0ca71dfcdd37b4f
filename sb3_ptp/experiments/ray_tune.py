"""The Ray Tune backend: the grid as a ``tune.Tuner`` over a ``grid_search`` of runs, one
CPU each, reporting the evaluations and a checkpoint at every evaluation point.

A trial resumes from its run directory's last checkpoint (the one it reported), so the
run directories must be on storage every node sees; ``Tuner.restore`` of an interrupted
grid re-launches the trials that had not finished. Needs the ``ray`` extra."""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch as th

from sb3_ptp.experiments.checkpoints import RunDirectory
from sb3_ptp.experiments.config import RunSpec
from sb3_ptp.experiments.runner import RunResult, run_one

#: environment variables that keep Tune quiet (set only where not set already): the
#: former output engine, silent at ``verbose=0``, and no warning about checkpoint syncs
QUIET_TUNE = {
    "RAY_AIR_NEW_OUTPUT": "0",
    "TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S": "0",
}


def _trainable(config: dict[str, Any]) -> None:
    """One trial: ``run_one`` with a ``tune.report`` at each checkpoint, and a last one
    with the :class:`RunResult`."""
    from ray import tune

    th.set_num_threads(1)
    spec = RunSpec.from_dict(config["run"])

    def report(rows: list[dict[str, Any]], folder: Path) -> None:
        metrics = {"env_steps": rows[0]["env_steps"]}
        for row in rows:
            for key, value in row.items():
                if key not in ("env_steps", "evaluation"):
                    metrics[f"{row['evaluation']}/{key}"] = value
        tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(str(folder)))

    tune.report(asdict(run_one(spec, on_checkpoint=report)))


def trial_name(trial: Any) -> str:
    """``learner_env_seed<k>`` (Tune's default spells the whole config out)."""
    run = trial.config["run"]
    return f"{run['learner']}_{run['env_id'].replace('/', '_')}_seed{run['seed']}_{trial.trial_id}"


def grid_name(specs: list[RunSpec]) -> str:
    """The Tune experiment's name: the same grid restores, another one starts afresh."""
    digest = hashlib.sha1(json.dumps([asdict(s) for s in specs], sort_keys=True).encode())
    return f"tune_{digest.hexdigest()[:10]}"


def run_ray(
    specs: list[RunSpec], workers: int, address: str | None, tune_tables: bool = False
) -> tuple[list[RunResult], dict[str, str]]:
    """Run ``specs`` through Ray Tune, on the cluster at ``address`` or on a local Ray
    started with ``workers`` CPUs; returns the results and the errors by run name.

    Each result's ``resumed_from`` is its run's checkpoint before this call, as the local
    backend reports it: a trial that Tune does not relaunch (it finished in an earlier
    call) resumed from its last checkpoint, not from the 0 of its first report.

    :param tune_tables: print Tune's status tables (default: quiet)
    """
    import ray

    checkpointed = {spec.name: RunDirectory(spec).state() for spec in specs}
    logging_level = logging.INFO if tune_tables else logging.WARNING
    if not tune_tables:  # Tune's banner and its warnings about frequent small checkpoints
        for variable, quiet in QUIET_TUNE.items():
            os.environ.setdefault(variable, quiet)

    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, logging_level=logging_level, log_to_driver=tune_tables)
        else:
            ray.init(
                num_cpus=workers,
                include_dashboard=False,
                logging_level=logging_level,
                log_to_driver=tune_tables,
            )
    try:
        grid = _tuner(specs, workers, tune_tables).fit()
    finally:
        if started_here:
            ray.shutdown()
    results, errors = [], {}
    for result in grid:
        spec = RunSpec.from_dict(result.config["run"])
        if result.error is not None:
            errors[spec.name] = str(result.error)
        else:
            metrics = result.metrics or {}
            before = checkpointed.get(spec.name)
            results.append(
                RunResult(
                    spec.name,
                    0 if before is None else before.env_steps,
                    int(metrics.get("env_steps", 0)),
                    float(metrics.get("wall_s", 0.0)),
                )
            )
    return results, errors


def _tuner(specs: list[RunSpec], workers: int, tune_tables: bool) -> Any:
    """A new ``tune.Tuner`` of the grid, or the restored one of an interrupted run of it."""
    from ray import tune

    storage = Path(specs[0].root) / specs[0].experiment / "ray"
    name = grid_name(specs)
    trainable = tune.with_resources(_trainable, {"cpu": 1})
    if tune.Tuner.can_restore(str(storage / name)):
        return tune.Tuner.restore(str(storage / name), trainable, resume_errored=True)
    return tune.Tuner(
        trainable,
        param_space={"run": tune.grid_search([asdict(spec) for spec in specs])},
        tune_config=tune.TuneConfig(
            max_concurrent_trials=workers,
            trial_name_creator=trial_name,
            trial_dirname_creator=trial_name,
        ),
        run_config=tune.RunConfig(
            name=name,
            storage_path=str(storage),
            checkpoint_config=tune.CheckpointConfig(num_to_keep=1),
            verbose=1 if tune_tables else 0,
        ),
    )
