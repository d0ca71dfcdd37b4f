"""A progress bar over a grid's env steps with an ETA, for both backends: it reads each
run's last checkpoint (``state.json``), which every backend writes, from a thread of the
runner's process."""

from __future__ import annotations

import threading
from types import TracebackType

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from sb3_ptp.experiments.checkpoints import RunDirectory
from sb3_ptp.experiments.config import RunSpec

#: seconds between two reads of the runs' checkpoints
POLL_S = 2.0


def grid_env_steps(specs: list[RunSpec]) -> tuple[int, int]:
    """Env steps checkpointed so far over ``specs``, and the grid's total (each run's
    budget: its last evaluation point)."""
    done = 0
    for spec in specs:
        state = RunDirectory(spec).state()
        done += 0 if state is None else min(state.env_steps, spec.eval_steps[-1])
    return done, sum(spec.eval_steps[-1] for spec in specs)


class GridProgress:
    """``with GridProgress(specs): run the grid`` shows the env steps checkpointed out of
    the grid's total, runs finished, time elapsed and an ETA from the steps trained in
    this sitting (steps resumed from earlier sittings count as done, not as speed).

    :param specs: the runs of the grid
    :param enabled: False shows nothing (no thread, no output)
    :param console: where to draw (default: rich's console on stdout)
    """

    def __init__(
        self, specs: list[RunSpec], enabled: bool = True, console: Console | None = None
    ) -> None:
        self.specs = specs
        self.enabled = enabled
        self.console = console
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._progress: Progress | None = None

    def _runs_finished(self) -> int:
        finished = 0
        for spec in self.specs:
            run = RunDirectory(spec)
            finished += run.finished(run.state())
        return finished

    def _update(self) -> None:
        done, total = grid_env_steps(self.specs)
        self._progress.update(
            self._task, completed=done, total=total, runs=f"{self._runs_finished()}"
        )

    def _poll(self) -> None:
        while not self._stop.wait(POLL_S):
            self._update()

    def __enter__(self) -> GridProgress:
        if not self.enabled:
            return self
        done, total = grid_env_steps(self.specs)
        self._progress = Progress(
            TextColumn("[bold]grid"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("env steps, {task.fields[runs]}/" + f"{len(self.specs)} runs"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=self.console,
        )
        self._progress.start()
        # resumed steps count as done from the start, so the ETA is this sitting's speed
        self._task = self._progress.add_task(
            "grid", total=total, completed=done, runs=f"{self._runs_finished()}"
        )
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if not self.enabled:
            return
        self._stop.set()
        self._thread.join()
        self._update()
        self._progress.stop()
