"""``python -m sb3_ptp.experiments list`` / ``run NAME`` / ``plot NAME`` / ``table NAME``:
see ``docs/experiments.md``."""

from __future__ import annotations

import argparse
import sys

from sb3_ptp.experiments.config import ConfigError, load_experiment, packaged_experiments
from sb3_ptp.experiments.experiment import BACKENDS, DEFAULT_ROOT, RunsFailed, run_experiment
from sb3_ptp.experiments.plots import plot_experiment
from sb3_ptp.experiments.tables import COLUMNS, experiment_tables


def experiment_list() -> str:
    """One line per packaged experiment: its name, grid, cost and description."""
    lines = []
    for name in packaged_experiments():
        experiment = load_experiment(name)
        lines.append(
            f"{name}: {len(experiment.learners)} learners x {len(experiment.envs)} envs x "
            f"{len(experiment.seeds)} seeds = {experiment.n_runs} runs of "
            f"{experiment.budget:,} env steps ({experiment.n_runs * experiment.budget:,} in "
            f"all, {experiment.n_evaluation_episodes:,} evaluation episodes)"
            + ("; trains a VAE first" if experiment.vae is not None else "")
            + f"\n    {experiment.description}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sb3_ptp.experiments", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("list", help="the packaged experiments, their grids and costs")
    run = commands.add_parser("run", help="run (or resume) an experiment's grid")
    run.add_argument("name", help="a packaged experiment (e.g. pointmass_fig1) or a .yml path")
    run.add_argument("--backend", default="local", choices=BACKENDS)
    run.add_argument("--workers", type=int, help="runs at a time (default: one per CPU core)")
    run.add_argument("--address", help="--backend ray: address of a running Ray cluster")
    run.add_argument("--root", default=DEFAULT_ROOT, help="folder of the run directories")
    run.add_argument("--learners", nargs="+", help="only these learners of the grid")
    run.add_argument("--envs", nargs="+", help="only these env ids of the grid")
    run.add_argument("--seeds", nargs="+", type=int, help="only these seeds of the grid")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument(
        "--tune-tables", action="store_true", help="--backend ray: print Tune's status tables"
    )
    plot = commands.add_parser("plot", help="plot an experiment's CSVs (and a planned GIF)")
    plot.add_argument("name", help="the experiment's name")
    plot.add_argument("--root", default=DEFAULT_ROOT, help="folder of the run directories")
    plot.add_argument("--no-gif", action="store_true", help="skip the planned-episode GIFs")
    table = commands.add_parser("table", help="markdown tables of an experiment's CSVs")
    table.add_argument("name", help="the experiment's name")
    table.add_argument("--root", default=DEFAULT_ROOT, help="folder of the run directories")
    table.add_argument(
        "--metrics", nargs="+", default=["success_final", "final_distance"], choices=COLUMNS
    )
    args = parser.parse_args(argv)
    try:
        if args.command == "list":
            print(experiment_list())
        elif args.command == "run":
            for result in run_experiment(
                args.name,
                args.root,
                args.backend,
                args.workers,
                args.address,
                args.learners,
                args.envs,
                args.seeds,
                progress=not args.no_progress,
                tune_tables=args.tune_tables,
            ):
                print(
                    f"{result.name}: {result.env_steps} env steps (from {result.resumed_from}), "
                    f"{result.wall_s:.1f} s"
                )
        elif args.command == "plot":
            for path in plot_experiment(args.name, args.root, gif=not args.no_gif):
                print(path)
        else:
            print(experiment_tables(args.name, args.root, tuple(args.metrics)))
    except (ConfigError, RunsFailed, FileNotFoundError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
