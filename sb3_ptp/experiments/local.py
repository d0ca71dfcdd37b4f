"""The default backend: a pool of local processes, each run in a fresh process of its own
with one torch thread (small networks gain nothing from more, and runs share the cores).
A worker whose runner process is gone exits, so that no orphan goes on writing a run that
a new runner resumes."""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import threading
from concurrent.futures import ProcessPoolExecutor, as_completed

import torch as th

from sb3_ptp.experiments.config import RunSpec
from sb3_ptp.experiments.runner import RunResult, run_one


def _exit_with_parent() -> None:
    """In a pool worker: block until the runner process ends (SIGTERM, SIGKILL), then exit.
    Exiting at any point is safe: a run resumes from the checkpoint that its
    ``state.json`` names."""
    multiprocessing.connection.wait([multiprocessing.parent_process().sentinel])
    os._exit(1)


def _init_worker() -> None:
    th.set_num_threads(1)
    threading.Thread(target=_exit_with_parent, daemon=True).start()


def run_local(specs: list[RunSpec], workers: int) -> tuple[list[RunResult], dict[str, str]]:
    """Run ``specs`` on ``workers`` processes; returns the results and, by run name, the
    error of each run that failed (the others go on)."""
    results, errors = [], {}
    with ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
        max_tasks_per_child=1,
    ) as pool:
        futures = {pool.submit(run_one, spec): spec for spec in specs}
        for future in as_completed(futures):
            try:
                results.append(future.result())
            except Exception as error:  # reported with the others at the end
                errors[futures[future].name] = f"{type(error).__name__}: {error}"
    return results, errors
