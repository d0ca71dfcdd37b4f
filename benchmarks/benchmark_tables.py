"""Tables of docs/benchmarks.md (and of the guides that show them) made from their result
files (:mod:`doc_tables`).

Each ``*_rows`` function reads the JSON files it is given and returns its table's
markdown lines; :data:`DOC_TABLES` gives each the files in ``benchmarks/results/`` that
the docs cite. The learning files are read by :func:`table_format.checkpoint_scores`.

    .venv/bin/python benchmarks/doc_tables.py   # rewrites these tables (and every other)
"""

from __future__ import annotations

import csv
import statistics
from collections.abc import Sequence
from pathlib import Path

from doc_tables import DocTable
from results_tables import LATENT, WITH_EQ5, WITHOUT_EQ5
from table_format import (
    RESULTS,
    checkpoint_scores,
    joined,
    kilo,
    load,
    markdown,
    mean_number,
)

#: the doc these tables are in
DOC = "docs/benchmarks.md"


def per_seed(values: dict[int, float | None], seeds: Sequence[int], digits: int = 0) -> str:
    """``values`` of ``seeds`` joined by " / " ("-": a seed not measured, "n/a": measured
    without a value)."""
    return joined(
        [
            ("n/a" if values[seed] is None else values[seed]) if seed in values else None
            for seed in seeds
        ],
        digits,
    )


def with_mean(values: dict[int, float | None], seeds: Sequence[int], digits: int = 0) -> str:
    """The mean of ``values`` then, with more than one seed, each seed's in brackets."""
    mean = mean_number(list(values.values()), digits)
    if not mean:
        return "n/a" if values else "-"
    return mean if len(seeds) == 1 else f"{mean} ({per_seed(values, seeds, digits)})"


def metric_values(
    cell: dict[int, dict], metric: str, scale: float = 1.0
) -> dict[int, float | None]:
    """Seed -> ``metric`` (times ``scale``) of one cell of :func:`checkpoint_scores`."""
    return {
        seed: None if scores.get(metric) is None else scale * scores[metric]
        for seed, scores in cell.items()
    }


def env_throughput_rows(paths: Sequence[Path]) -> list[str]:
    """Per run of ``env_throughput.py`` and env id: env steps/s, renderer frames/s and, for
    MuJoCo envs, the physics limit and the fraction of it reached."""

    def order(env_id: str) -> tuple[bool, bool, bool]:
        return ("Sawyer" in env_id, "Image" in env_id, "Test" in env_id)

    lines = [
        "| id | env steps/s | 48x48 renderer frames/s | physics limit (env steps/s) "
        "| fraction of limit | file |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for path in paths:
        envs = load(path)["envs"]
        for env_id in sorted(envs, key=order):
            env = envs[env_id]
            limit = env.get("env_steps_per_s_limit")
            physics = f"{limit:,.0f} | {env['fraction_of_physics_limit']:.2f}" if limit else " | "
            lines.append(
                f"| `{env_id}` | {env['env_steps_per_s']:,.0f} "
                f"| {env['renderer_48x48_frames_per_s']:,.0f} | {physics} | `{Path(path).name}` |"
            )
    return lines


def tdm_throughput_rows(paths: Sequence[Path]) -> list[str]:
    """Per run of ``tdm_throughput.py``: median env steps/s of each method and the median
    of the rounds' speedups (its range); then, per number of envs with several runs, the
    median over all their rounds."""
    lines = [
        "| envs | steps x rounds | TDM | TDM (autograd) | TD3+HER | TDM / TD3+HER (rounds' range) "
        "| autograd / TD3+HER | file |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    runs_by_envs: dict[int, list[dict[str, list[float]]]] = {}
    for path in paths:
        run = load(path)
        settings, rates, rounds = run["settings"], run["median_steps_per_s"], run["round_speedups"]
        lines.append(
            f"| {settings['n_envs']} | {settings['steps']} x {settings['rounds']} "
            f"| {rates['TDM']:.0f} | {rates['TDM (autograd)']:.0f} | {rates['TD3+HER']:.0f} "
            f"| **{run['speedup']:.2f}x** ({min(rounds['TDM']):.2f}-{max(rounds['TDM']):.2f}) "
            f"| {run['autograd_speedup']:.2f}x | `{Path(path).name}` |"
        )
        runs_by_envs.setdefault(settings["n_envs"], []).append(rounds)
    for n_envs, runs in runs_by_envs.items():
        if len(runs) < 2:
            continue
        tdm = [ratio for rounds in runs for ratio in rounds["TDM"]]
        autograd = [ratio for rounds in runs for ratio in rounds["TDM (autograd)"]]
        share = sum(ratio >= 1.5 for ratio in tdm) / len(tdm)
        lines.append(
            f"| {n_envs} | the {len(runs)} runs' {len(tdm)} rounds | | | "
            f"| **{statistics.median(tdm):.2f}x** ({100 * share:.0f}% of rounds >= 1.5x) "
            f"| {statistics.median(autograd):.2f}x | |"
        )
    return lines


def envs_rows(sides: dict[int, tuple[Path, Path]], steps: int = 40000) -> list[str]:
    """Per number of envs (its learning file, its planner file): the TDM alone, CEM with
    the validity check and graph search on the test task per seed with their means, and
    each seed's training seconds."""
    body = []
    for n_envs, (learning, planners) in sides.items():
        trained = checkpoint_scores([learning])[("tdm_short", "mf_tdm_short", steps)]
        planned = checkpoint_scores([planners])
        seeds = sorted(trained)
        cells = [per_seed(metric_values(trained, "success_rate", 100), seeds) + "%"]
        for name in ("test/cem_valid", "test/graph"):
            success = metric_values(planned[("tdm_short", name, steps)], "success_rate", 100)
            cells += [per_seed(success, seeds) + "%", mean_number(list(success.values()), 0) + "%"]
        seconds = {seed: scores["train_wall_s"] for seed, scores in trained.items()}
        body.append([str(n_envs), *cells, per_seed(seconds, seeds)])
    header = ["envs", "MF TDM alone", "CEM + validity, seeds 0 / 1 / 2", "mean"]
    return markdown([*header, "graph, seeds 0 / 1 / 2", "mean", "training s per seed"], body)


def grid_rows(
    paths: Sequence[Path],
    rows: Sequence[tuple[str, str, str]],
    steps: Sequence[int],
    metric: str = "success_rate",
) -> list[str]:
    """One row per (learner, evaluation, label) of ``rows``, one column per env steps:
    ``metric``'s mean over seeds and each seed's in brackets (a success in %)."""
    scores = checkpoint_scores(paths)
    seeds = sorted({seed for cell in scores.values() for seed in cell})
    scale, digits, unit = (100, 0, " (%)") if metric == "success_rate" else (1, 2, "")
    body = [
        [
            label,
            *(
                with_mean(
                    metric_values(scores.get((learner, evaluation, s), {}), metric, scale),
                    seeds,
                    digits,
                )
                for s in steps
            ),
        ]
        for learner, evaluation, label in rows
    ]
    return markdown([f"{metric}{unit}", *(kilo(s) for s in steps)], body)


def final_rows(paths: Sequence[Path], rows: Sequence[tuple[str, str, int, str]]) -> list[str]:
    """One row per (learner, evaluation, env steps, label) of a single-seed Sawyer
    evaluation: success, the hand's and puck's final distances to their goals, the share
    ending within 0.12 m, the mean steps to success and the training seconds."""
    scores = checkpoint_scores(paths)
    lines = [
        "| evaluation | env steps | episodes | success | hand distance (m) | puck distance (m) "
        "| within 0.12 m | steps to success | training s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for learner, evaluation, steps, label in rows:
        (run,) = scores[(learner, evaluation, steps)].values()
        to_success = run["mean_steps_to_success"]
        to_success = "n/a" if to_success is None else f"{to_success:.0f}"
        lines.append(
            f"| {label} | {kilo(steps)} | {run['n_episodes']} | {100 * run['success_rate']:.0f}% "
            f"| {run['final_hand_distance']:.2f} | {run['final_puck_distance']:.2f} "
            f"| {100 * run['final_is_success_0.12']:.0f}% "
            f"| {to_success} | {run['train_wall_s']:,.0f} |"
        )
    return lines


def series_rows(paths: Sequence[Path], rows: Sequence[tuple[str, str, str]]) -> list[str]:
    """One row per (learner, evaluation, label) of a single-seed run: its success at every
    checkpoint, its best checkpoint and the puck's final distance at the last."""
    scores = checkpoint_scores(paths)
    lines = [
        "| learner | checkpoints | success at each (%) | best | puck distance at the last (m) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for learner, evaluation, label in rows:
        points = {  # env steps -> the one seed's scores
            at: next(iter(cell.values()))
            for (of, name, at), cell in sorted(scores.items())
            if (of, name) == (learner, evaluation)
        }
        steps = sorted(points)
        success = {s: 100 * points[s]["success_rate"] for s in steps}
        best = max(steps, key=success.get)
        peak = f"{success[best]:.0f}% at {kilo(best)}" if success[best] else "none"
        lines.append(
            f"| {label} | {kilo(steps[0])} to {kilo(steps[-1])}, every {kilo(steps[1] - steps[0])} "
            f"| {' '.join(f'{success[s]:.0f}' for s in steps)} "
            f"| {peak} "
            f"| {points[steps[-1]]['final_puck_distance']:.2f} |"
        )
    return lines


#: the image pointmass's evaluations (``ptp_learning.py``) and their columns
PIXEL_COLUMNS = (
    ("graph_calibrated", "graph search"),
    ("ptp_graph_calibrated", "PTP from the graph's path"),
    ("graph_start_no_projection_calibrated", "the same, no projection"),
    ("ptp_calibrated", "PTP from the prior"),
    ("no_projection_calibrated", "CEM from the prior, no projection"),
    ("mf_tdm_short", "MF TDM short"),
)


def pixel_rows(rows: Sequence[tuple[str, Sequence[Path]]], steps: int = 100000) -> list[str]:
    """One row per (label, files) of latent TDMs: each evaluation's success per seed."""
    body = []
    for label, paths in rows:
        scores = checkpoint_scores(paths)
        seeds = sorted({seed for cell in scores.values() for seed in cell})
        cells = []
        for evaluation, _ in PIXEL_COLUMNS:
            cell = scores.get(("tdm_short", evaluation, steps))
            cells.append(
                per_seed(metric_values(cell, "success_rate", 100), seeds) + "%" if cell else "-"
            )
        body.append([label, *cells])
    return markdown(["VAE, reward", *(label for _, label in PIXEL_COLUMNS)], body)


def latent_costs_rows(path: Path) -> list[str]:
    """The image pipeline's costs against their floors (``latent_costs.py``)."""
    costs = load(path)
    step, vec, plan = costs["step"], costs["vec_step"], costs["planning"]

    def ratio(part: dict) -> str:
        low, high = part["wrapper_over_floor_range"]
        return f"**{part['wrapper_over_floor']:.2f}x** ({low:.2f}-{high:.2f})"

    floor = plan["project_s"] + plan["value_s"]
    return [
        "| cost | measured | floor | ratio (rounds' range) |",
        "| --- | --- | --- | --- |",
        f"| `LatentGoalWrapper`'s env step (1 env) | {1e3 * step['wrapper_s']:.2f} ms "
        f"| {1e3 * step['bare_plus_encode_s']:.2f} ms (bare step {1e3 * step['bare_s']:.2f} ms "
        f"+ one encoder forward) | {ratio(step)} |",
        f"| `VecLatentGoalWrapper`'s step ({vec['n_envs']} envs) | {1e3 * vec['wrapper_s']:.2f} ms "
        f"| {1e3 * vec['bare_plus_encode_s']:.2f} ms (bare step {1e3 * vec['bare_s']:.2f} ms "
        f"+ one batched forward) | {ratio(vec)} |",
        f"| PTP replanning ({plan['projected_candidates_per_plan']:,.0f} projected candidates) "
        f"| {plan['plan_s']:.2f} s | {floor:.2f} s (projections {plan['project_s']:.2f} s "
        f"+ value calls {plan['value_s']:.2f} s) | **{plan['plan_over_floor']:.2f}x** |",
        f"| VAE training (48x48) | {costs['vae_images_per_s']:,.0f} images/s | | |",
    ]


#: what each VAE of ``vae_projection.py`` is
PROJECTION_VAES = {
    "outputs/ptp15/vae": "10k samples, 15 epochs (the example's budget)",
    "outputs/ptp16/vae": "50k samples, 10 epochs (the benchmarks' budget)",
}


def vae_projection_rows(path: Path) -> list[str]:
    """Per VAE of ``vae_projection.py`` (medians): how far apart neighbouring frames'
    latents lie, how far a projection moves a real latent, and how near a real latent
    the prior's draws and perturbed real latents lie before and after projections."""
    body = []
    for name, vae in load(path)["vaes"].items():
        draws = vae["prior_draws_to_manifold_by_projections"]
        perturbed = vae["perturbed_to_manifold"]["0.3"]
        body.append(
            [
                f"{PROJECTION_VAES[name]}, `{name}`",
                f"{vae['neighbour_latent_distance']['p50']:.2f}",
                f"{vae['round_trip_distance']['p50']:.2f}",
                f"{100 * vae['round_trip_keeps_its_frame']:.0f}%",
                ", ".join(f"{draws[n]['p50']:.2f}" for n in ("0", "1", "3")),
                f"{perturbed['before']['p50']:.2f}, {perturbed['projected']['p50']:.2f}",
            ]
        )
    header = [
        "VAE",
        "neighbouring frames' latents apart",
        "a real latent moved by one projection",
        "projection keeps its frame",
        "prior draws to the nearest real latent: before, after 1, after 3 projections",
        "perturbed real latents: before, after 1 projection",
    ]
    return markdown(header, body)


def planning_latency_rows(path: Path) -> list[str]:
    """One replanning against its network floor (``planning_latency.py``)."""
    latency = load(path)
    return [
        "| replanning (median) | network floor (median) | ratio | target |",
        "| --- | --- | --- | --- |",
        f"| {latency['median_replanning_ms']:.0f} ms | {latency['median_floor_ms']:.0f} ms "
        f"| {latency['median_ratio']:.2f}x | <= {latency['target_ratio']}x |",
    ]


def results(*names: str) -> list[Path]:
    """The result files ``names`` (in ``benchmarks/results/``)."""
    return [RESULTS / name for name in names]


#: the Sawyer benchmark's files
SAWYER_FILES = results(
    "sawyer_learning_long_tdm_short.json",
    "sawyer_learning_long_td3_her.json",
    "sawyer_planning_adaptive.json",
)
SAWYER_ROWS = (
    ("tdm_short", "mf_tdm_short", "MF TDM short"),
    ("tdm_short", "planning_tdm", "Planning TDM, paper's schedule"),
    ("tdm_short", "planning_tdm_adaptive", "the same, adaptive horizon"),
    ("td3_her", "td3_her", "TD3+HER"),
)

#: the image pointmass rows: each VAE and reward with the files of its TDMs
PIXEL_ROWS = (
    ("Eq. 5 weight 1, true-state reward", results(*WITH_EQ5)),
    ("Eq. 5 weight 0, true-state reward", results(*WITHOUT_EQ5)),
    ("Eq. 5 weight 1, latent reward", results(*LATENT)),
)


def runner_scaling_rows(path: Path) -> list[str]:
    """The experiment runner on a reduced grid: per configuration, its runs, the grid's
    wall-clock, the runs' own seconds summed and how many ran at a time."""
    lines = [
        "| configuration | runs | wall-clock | runs' own seconds, summed | runs at a time |",
        "| --- | --- | --- | --- | --- |",
    ]
    for row in load(path)["configurations"]:
        lines.append(
            f"| {row['configuration']} | {row['runs']} | {row['wall_s']:.0f} s "
            f"| {row['runs_own_s']:.0f} s | {row['runs_at_a_time']:.2f} |"
        )
    return lines


def runner_cost_rows(grids: Sequence[Path]) -> list[str]:
    """Per grid of the experiment runner (a folder of run folders): its runs, each run's
    training and evaluation seconds (``state.json``, ``evaluations.csv``), the costliest
    evaluation and the runs' hours summed, as one core spent them."""
    body = []
    for grid in grids:
        training, evaluating, per_point = [], [], {}
        for run in sorted(grid.glob("*/*/seed*")):
            training.append(load(run / "state.json")["train_wall_s"])
            with (run / "evaluations.csv").open(newline="") as file:
                rows = list(csv.DictReader(file))
            evaluating.append(sum(float(row["eval_wall_s"]) for row in rows))
            for row in rows:
                name = row["evaluation"]
                per_point[name] = max(per_point.get(name, 0.0), float(row["eval_wall_s"]))
        costliest = max(per_point, key=per_point.__getitem__)
        body.append(
            [
                f"`{grid.name}`",
                str(len(training)),
                f"{min(training):,.0f}-{max(training):,.0f}",
                f"{min(evaluating):,.0f}-{max(evaluating):,.0f}",
                f"`{costliest}`, up to {per_point[costliest]:,.0f} s",
                f"{(sum(training) + sum(evaluating)) / 3600:.1f}",
            ]
        )
    header = [
        "grid",
        "runs",
        "training s per run",
        "evaluation s per run",
        "costliest evaluation (one point)",
        "hours of one core, all runs",
    ]
    return markdown(header, body)


def demo_rows(path: Path) -> list[str]:
    """The demo's figures: success on the test task of the TDM alone and of each planner,
    with the milliseconds a plan took, and the training's seconds."""
    result = load(path)
    names = {
        "mf_tdm_short": "the TDM alone",
        "paper": "the paper's schedule",
        "cem": "CEM over the steps",
        "graph": "graph search (default)",
    }
    lines = [
        f"| {result['settings']['steps'] // 1000}k-step TDM, {result['test_episodes']} test "
        f"episodes, trained in {result['train_s']:.0f} s | success | ms per plan |",
        "| --- | --- | --- |",
    ]
    for key, success in result["success"].items():
        ms = result["plan_ms"].get(key)
        shown = "-" if ms is None else f"{ms:.0f}"
        lines.append(f"| {names.get(key, key)} | {100 * success:.0f}% | {shown} |")
    return lines


def runner_startup_rows(path: Path) -> list[str]:
    """The runner's start-up per commit: the median and every repeat's wall-clock."""
    result = load(path)
    lines = [
        f"| commit | command | median of {result['repeats']} | each run |",
        "| --- | --- | --- | --- |",
    ]
    for row in result["rows"]:
        each = " / ".join(f"{t:.1f}" for t in row["wall_s"])
        lines.append(f"| {row['commit']} | `{row['command']}` | {row['median_s']:.1f} s | {each} |")
    return lines


#: the tables this module makes
DOC_TABLES: list[DocTable] = [
    DocTable(
        "env_throughput",
        DOC,
        lambda: env_throughput_rows(
            results("env_throughput.json", "env_throughput_sawyer_state.json")
        ),
    ),
    DocTable(
        "tdm_throughput",
        DOC,
        lambda: tdm_throughput_rows(
            results(
                *(f"tdm_throughput_1env{run}.json" for run in ("", "_run2", "_run3", "_run4")),
                "tdm_throughput_8envs.json",
            )
        ),
    ),
    DocTable(
        "tdm_envs",
        DOC,
        lambda: envs_rows(
            {
                n: (
                    RESULTS / f"pointmass_sparse_40k_tdm_short_envs{n}.json",
                    RESULTS / f"planner_comparison_tdm_short_40k_envs{n}.json",
                )
                for n in (1, 8)
            }
        ),
    ),
    DocTable(
        "planning_latency",
        DOC,
        lambda: planning_latency_rows(RESULTS / "planning_latency.json"),
    ),
    DocTable(
        "pointmass_her_sparse",
        DOC,
        lambda: grid_rows(
            results("pointmass_sparse_100k_td3_her.json", "pointmass_sparse_100k_sac_her.json"),
            [("td3_her", "td3_her", "TD3+HER"), ("sac_her", "td3_her", "SAC+HER")],
            (40000, 100000),
        ),
    ),
    DocTable(
        "sawyer_learning",
        DOC,
        lambda: grid_rows(
            SAWYER_FILES,
            SAWYER_ROWS,
            (50000, 100000, 150000, 200000, 250000, 300000, 400000, 500000),
        ),
    ),
    DocTable(
        "sawyer_final",
        DOC,
        lambda: final_rows(
            results("sawyer_final_500k_tdm_short.json", "sawyer_final_250k_td3_her.json"),
            [
                ("tdm_short", "mf_tdm_short", 500000, "MF TDM short"),
                ("tdm_short", "planning_tdm", 500000, "Planning TDM, paper's schedule"),
                ("tdm_short", "planning_tdm_adaptive", 500000, "the same, adaptive horizon"),
                ("td3_her", "td3_her", 250000, "TD3+HER"),
            ],
        ),
    ),
    DocTable(
        "sawyer_her_sparse",
        DOC,
        lambda: series_rows(
            results("sawyer_sparse_500k_td3_her.json", "sawyer_sparse_500k_sac_her.json"),
            [("td3_her", "td3_her", "TD3+HER"), ("sac_her", "td3_her", "SAC+HER")],
        ),
    ),
    DocTable("pixels", DOC, lambda: pixel_rows(PIXEL_ROWS)),
    DocTable("latent_costs", DOC, lambda: latent_costs_rows(RESULTS / "latent_costs_4envs.json")),
    # the same tables where the guides show them
    DocTable("guide-pixels", "docs/guide.md", lambda: pixel_rows(PIXEL_ROWS)),
    DocTable(
        "vae-projection",
        "docs/vae.md",
        lambda: vae_projection_rows(RESULTS / "vae_projection.json"),
    ),
    DocTable("guide-demo", "docs/guide.md", lambda: demo_rows(RESULTS / "demo_main_job.json")),
    DocTable(
        "runner-startup",
        "docs/experiments.md",
        lambda: runner_startup_rows(RESULTS / "runner_startup.json"),
    ),
    DocTable(
        "runner-costs",
        "docs/experiments.md",
        lambda: runner_cost_rows(
            results(
                "runs_fig1/pointmass_fig1",
                "runs_tune_pointmass/pointmass_fig1_tuning",
                "runs_sawyer/sawyer_fig1",
                "runs_tune_sawyer/sawyer_fig1_tuning",
                *(
                    f"runs_fig2/pointmass_fig2{name}"
                    for name in (
                        "",
                        "_no_dynamics",
                        "_latent_reward",
                        "_tuning",
                        "_latent_reward_tuning",
                    )
                ),
            )
        ),
    ),
    DocTable(
        "runner-scaling",
        "docs/experiments.md",
        lambda: runner_scaling_rows(RESULTS / "runner_scaling.json"),
    ),
]
