"""What the generated tables of the docs share (``benchmark_tables.py``,
``results_tables.py``): the reader of the learning files and the formatting of a cell,
so that one figure reads and prints alike wherever it is shown.

The learning files (``pointmass_learning.py``, ``sawyer_learning.py``,
``evaluate_checkpoints.py``, ``planner_comparison.py``, ``ptp_learning.py``) share one
layout: ``runs``, each with its ``learner``, ``seed`` and ``checkpoints``, each checkpoint
with its ``env_steps``, ``train_wall_s`` and one dict of scores per evaluation (a planner
comparison's named ``task/evaluation``).
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from doc_tables import ROOT

#: where the result files are
RESULTS = ROOT / "benchmarks" / "results"

#: (learner, evaluation, env steps) -> seed -> that evaluation's scores
Scores = dict[tuple[str, str, int], dict[int, dict[str, Any]]]


def load(path: Path) -> Any:
    """The JSON value in ``path``."""
    return json.loads(Path(path).read_text())


def _measured(scores: dict[str, Any]) -> dict[str, Any]:
    """``scores`` without their wall-clock timings, which differ between two evaluations
    of the same models."""
    return {key: value for key, value in scores.items() if not key.endswith("wall_s")}


def checkpoint_scores(paths: Sequence[Path]) -> Scores:
    """Every evaluation's scores in the learning files ``paths``, by learner, evaluation,
    env steps and seed; each score dict also gets its checkpoint's ``train_wall_s``.

    A cell in two files (the same models evaluated again) is read once, from the first.

    :raises ValueError: if two files give one cell different scores (timings aside)
    """
    found: Scores = {}
    for path in paths:
        for run in load(path)["runs"]:
            for point in run["checkpoints"]:
                for name, scores in point.items():
                    if not isinstance(scores, dict) or "success_rate" not in scores:
                        continue
                    cell = found.setdefault((run["learner"], name, point["env_steps"]), {})
                    seed = run["seed"]
                    if seed in cell:
                        if _measured(cell[seed]) != _measured(scores):
                            raise ValueError(
                                f"{path}: {run['learner']} {name} at {point['env_steps']} seed "
                                f"{seed} differs from another file's"
                            )
                        continue
                    cell[seed] = {**scores, "train_wall_s": point.get("train_wall_s")}
    return found


def seeds_of(scores: Scores, evaluation: str, steps: int) -> dict[int, dict[str, Any]]:
    """Seed -> scores of ``evaluation`` at ``steps``, whichever learner ran it.

    :raises KeyError: if no learner or more than one ran it
    """
    cells = [cell for (_, name, at), cell in scores.items() if (name, at) == (evaluation, steps)]
    if len(cells) != 1:
        raise KeyError(f"{len(cells)} learners ran {evaluation!r} at {steps}, not one")
    return cells[0]


def kilo(steps: int) -> str:
    """Env steps as the tables write them: 40000 -> "40k"."""
    return f"{steps // 1000}k"


def markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A markdown table's lines."""
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def joined(values: Sequence[float | str | None], digits: int = 0, scale: float = 1.0) -> str:
    """Each seed's value (times ``scale``) joined by " / ": ``40 / 0 / 35``; a string as it
    is, ``-`` for ``None`` (a seed without one)."""

    def cell(value: float | str | None) -> str:
        if value is None:
            return "-"
        return value if isinstance(value, str) else f"{scale * value:.{digits}f}"

    return " / ".join(cell(value) for value in values)


def rates(values: Sequence[float | None]) -> str:
    """Each seed's rate in percent: ``40 / 0 / 35%``; ``-`` for a seed without one."""
    return joined(values, scale=100) + "%" if values else ""


def mean_rates(values: Sequence[float | None]) -> str:
    """The mean rate and each seed's: ``25% (40 / 0 / 35)``, or ``0%`` if all are equal."""
    mean = mean_rate(values)
    if not mean or len(set(values)) == 1:
        return mean
    return f"{mean} ({joined(values, scale=100)})"


def mean_rate(values: Sequence[float | None]) -> str:
    """The mean of the seeds' known rates in percent: ``25%``; empty if none."""
    known = [v for v in values if v is not None]
    return f"{100 * statistics.fmean(known):.0f}%" if known else ""


def numbers(values: Sequence[float | None], digits: int = 2) -> str:
    """Each seed's value: ``2.94 / 3.06 / 3.05``; ``-`` for a seed without one."""
    return "" if all(v is None for v in values) else joined(values, digits)


def mean_number(values: Sequence[float | None], digits: int = 2) -> str:
    """The mean of the seeds' known values: ``0.12``; empty if none."""
    known = [v for v in values if v is not None]
    return f"{statistics.fmean(known):.{digits}f}" if known else ""
