"""The experiment runner: named grids of learners x envs x seeds from YAML files, trained
in chunks between evaluation points, checkpointed, resumable, run on local processes or on
Ray Tune, plotted and tabulated (``python -m sb3_ptp.experiments``, ``docs/experiments.md``)."""

from sb3_ptp.experiments.config import ConfigError, Experiment, RunSpec, load_experiment
from sb3_ptp.experiments.experiment import RunsFailed, run_experiment
from sb3_ptp.experiments.metrics import METRICS, summarize
from sb3_ptp.experiments.plots import plot_experiment
from sb3_ptp.experiments.runner import RunResult, run_one
from sb3_ptp.experiments.tables import experiment_tables

__all__ = [
    "METRICS",
    "ConfigError",
    "Experiment",
    "RunResult",
    "RunSpec",
    "RunsFailed",
    "experiment_tables",
    "load_experiment",
    "plot_experiment",
    "run_experiment",
    "run_one",
    "summarize",
]
