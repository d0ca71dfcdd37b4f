"""The Python API of the runner: check a grid, then run it on a backend."""

from __future__ import annotations

import importlib.util
import json
import os
import time
from datetime import UTC, datetime
from pathlib import Path

from sb3_ptp.experiments.checks import check_grid
from sb3_ptp.experiments.config import ConfigError, load_experiment
from sb3_ptp.experiments.latent import experiment_vae, pending_vae
from sb3_ptp.experiments.progress import GridProgress
from sb3_ptp.experiments.runner import RunResult

BACKENDS = ("local", "ray")
DEFAULT_ROOT = "runs"
#: ``<root>/<experiment>/grid_log.jsonl``: a line per ``run`` of the grid (its start, wall
#: clock, backend, workers and run counts), so a grid's wall-clock is on record.
GRID_LOG = "grid_log.jsonl"


class RunsFailed(RuntimeError):
    """Some runs of a grid failed (the others finished); the message names each."""


def run_experiment(
    name: str | Path,
    root: str | Path = DEFAULT_ROOT,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    learners: list[str] | None = None,
    envs: list[str] | None = None,
    seeds: list[int] | None = None,
    progress: bool = False,
    tune_tables: bool = False,
) -> list[RunResult]:
    """Run the grid of experiment ``name`` (or the chosen learners, envs and seeds of it)
    under ``<root>/<name>/``, resuming every run from its last checkpoint. An experiment
    with a ``vae:`` section first trains (or copies) its VAE there, once.

    :param name: a packaged experiment (``configs/experiments/<name>.yml``) or a YAML path
    :param root: the folder of the run directories
    :param backend: ``"local"`` (a process pool) or ``"ray"`` (Ray Tune, the ``ray`` extra)
    :param workers: runs at a time (local processes, or the CPUs of a local Ray;
        default: one per CPU core, ``os.cpu_count()``)
    :param address: ``"ray"``: the address of a running Ray cluster to join
    :param progress: show a progress bar over the grid's env steps with an ETA
        (:class:`~sb3_ptp.experiments.progress.GridProgress`)
    :param tune_tables: ``"ray"``: print Tune's status tables and Ray's start-up log
        (default: quiet)
    :raises ConfigError: for bad input, before any run starts
    :raises RunsFailed: after the grid, if some runs failed
    """
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; choose from {list(BACKENDS)}")
    if workers is None:
        workers = os.cpu_count() or 1
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if address and backend != "ray":
        raise ConfigError("--address joins a Ray cluster: use it with --backend ray")
    if backend == "ray" and importlib.util.find_spec("ray") is None:
        raise ConfigError("--backend ray needs Ray: pip install -e '.[ray]'")
    experiment = load_experiment(name)
    experiment.check_selection(learners, envs, seeds)
    pending = pending_vae(experiment, root)
    if pending is not None:  # the grid's checks before the VAE is copied or trained
        vae_model, record = pending
        check_grid(experiment.runs(root, learners, envs, seeds, record), vae_model)
    vae = experiment_vae(experiment, root)  # trained here, once, before any run
    specs = experiment.runs(root, learners, envs, seeds, vae)
    # Checked once: after a check on the pending VAE, the saved one changes nothing that
    # the check covers (a copy has its weights; a VAE to train found no run directory
    # with a fingerprint, as none can carry the untrained VAE's hash).
    if pending is None:
        check_grid(specs)
    started, started_at = time.perf_counter(), datetime.now(UTC).isoformat()
    with GridProgress(specs, enabled=progress):
        if backend == "ray":
            from sb3_ptp.experiments.ray_tune import run_ray

            results, errors = run_ray(specs, workers, address, tune_tables)
        else:
            from sb3_ptp.experiments.local import run_local

            results, errors = run_local(specs, workers)
    record = {
        "started": started_at,
        "wall_s": round(time.perf_counter() - started, 2),
        "backend": backend,
        "workers": workers,
        "runs": len(specs),
        "trained": sum(result.env_steps > result.resumed_from for result in results),
        "failed": len(errors),
    }
    folder = Path(root) / experiment.name
    folder.mkdir(parents=True, exist_ok=True)
    with (folder / GRID_LOG).open("a") as log:
        log.write(json.dumps(record) + "\n")
    if errors:
        raise RunsFailed(
            f"{len(errors)} of {len(specs)} runs failed:\n"
            + "\n".join(f"  {run}: {error}" for run, error in sorted(errors.items()))
        )
    return sorted(results, key=lambda result: result.name)
