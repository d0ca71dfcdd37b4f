"""The tables of docs/results.md and the README (benchmarks/results_tables.py), and the
readers of benchmarks/learning_table.py and benchmarks/planner_table.py, on small result
files written here."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import results_tables as rt  # noqa: E402
from learning_table import collect  # noqa: E402
from planner_table import collect as planner_cells  # noqa: E402

#: (evaluation, env steps, seed) -> that evaluation's scores
Cells = dict[tuple[str, int, int], dict[str, float | None]]
CSV_COLUMNS = (
    "env_steps",
    "evaluation",
    "n_episodes",
    "success_final",
    "success_any",
    "steps_to_success",
    "steps_over_oracle",
    "final_distance",
    "train_wall_s",
    "eval_wall_s",
)


def bench(path: Path, cells: Cells, learner: str = "tdm_short") -> None:
    """A benchmark script's JSON file holding ``cells``."""
    runs: dict[int, dict[int, dict]] = {}
    for (evaluation, steps, seed), scores in cells.items():
        point = runs.setdefault(seed, {}).setdefault(steps, {"env_steps": steps})
        point["train_wall_s"] = 1.0
        point[evaluation] = scores
    body = [
        {"learner": learner, "seed": seed, "checkpoints": list(points.values())}
        for seed, points in runs.items()
    ]
    path.write_text(json.dumps({"settings": {}, "runs": body}))


def empty(root: Path, names: tuple[str, ...]) -> None:
    """Result files without runs, where a table reads more files than a test fills."""
    for name in names:
        if not (root / name).exists():
            (root / name).write_text(json.dumps({"settings": {}, "runs": []}))


def success(*per_seed: float, steps: int, evaluation: str, **more: float) -> Cells:
    """``evaluation``'s success rate per seed (seed 0 first) at ``steps``."""
    return {
        (evaluation, steps, seed): {"success_rate": rate, **more}
        for seed, rate in enumerate(per_seed)
    }


def runner(folder: Path, learner: str, seed: int, rows: list[dict[str, object]]) -> None:
    """One run's ``evaluations.csv`` of the experiment runner under ``folder``."""
    run = folder / learner / "ptp_Env-v0" / f"seed{seed}"
    run.mkdir(parents=True)
    with (run / "evaluations.csv").open("w", newline="") as file:
        writer = csv.DictWriter(file, CSV_COLUMNS, restval="")
        writer.writeheader()
        writer.writerows(rows)


def grid(
    folder: Path, learner: str, curves: dict[str, list[list[float]]], steps: list[int]
) -> None:
    """Three seeds of ``learner``: evaluation -> per step, each seed's success (final
    distance 1 + success)."""
    for seed in range(3):
        rows = [
            {
                "env_steps": step,
                "evaluation": name,
                "success_final": values[i][seed],
                "success_any": values[i][seed],
                "final_distance": 1 + values[i][seed],
            }
            for name, values in curves.items()
            for i, step in enumerate(steps)
        ]
        runner(folder, learner, seed, rows)


# --- cells ----------------------------------------------------------------------------


def test_cells_in_either_style_and_setting_names() -> None:
    assert rt.formatted([0.4, 0.0, 0.35], True, rt.SEEDS) == "40 / 0 / 35%"
    assert rt.formatted([0.4, 0.0, 0.35], True, rt.MEAN) == "25% (40 / 0 / 35)"
    assert rt.formatted([2.944, 3.0, None], False, rt.SEEDS) == "2.94 / 3.00 / -"
    assert rt.formatted([0.1, 0.2, None], False, rt.MEAN) == "0.15"
    assert rt.setting_words("scale10_lr3e-4") == "reward scale 10, lr 3e-4"
    assert rt.setting_words("h15_lr1e-3") == "horizon 15, lr 1e-3"


# --- the readers of learning_table.py and planner_table.py ---------------------------


def test_learning_table_collects_each_metric_over_seeds(tmp_path: Path) -> None:
    bench(tmp_path / "a.json", success(0.5, steps=100, evaluation="td3_her"))
    bench(tmp_path / "b.json", {("td3_her", 100, 1): {"success_rate": 0.25}})
    assert collect([str(tmp_path / "a.json"), str(tmp_path / "b.json")])[("td3_her", 100)][
        "success_rate"
    ] == [0.5, 0.25]


def test_planner_table_collects_task_and_evaluation_per_seed(tmp_path: Path) -> None:
    run = {"learner": "sac_her", "seed": 2, "checkpoints": [{"env_steps": 40000}]}
    run["checkpoints"][0]["test/cem"] = {"success_rate": 0.97}
    (tmp_path / "p.json").write_text(json.dumps({"runs": [run]}))
    cells = planner_cells([str(tmp_path / "p.json")])
    assert cells[("sac_her", 40000, "test", "cem")] == {2: {"success_rate": 0.97}}


# --- claim 1 and the README ---------------------------------------------------------


@pytest.fixture
def pointmass(tmp_path: Path) -> Path:
    k = 1000
    alone = {}
    for step, long, short, td3 in ((20 * k, 0.2, 0.0, 0.0), (40 * k, 0.6, 0.0, 0.1)):
        alone |= success(long, long, long, steps=step, evaluation="mf_tdm_long")
        alone |= success(short, short, short, steps=step, evaluation="mf_tdm_short")
        alone |= success(td3, 0.0, 0.2, steps=step, evaluation="td3_her")
    for step in (60 * k, 100 * k):
        alone |= success(1.0, 0.9, 0.8, steps=step, evaluation="mf_tdm_long")
        alone |= success(0.0, 0.0, 0.0, steps=step, evaluation="mf_tdm_short")
        alone |= success(0.5, 0.5, 0.5, steps=step, evaluation="td3_her")
    bench(tmp_path / "pointmass_learning_100k_tdm_long.json", alone)
    fixed = success(0.7, 0.2, 0.3, steps=20 * k, evaluation="planning_tdm_valid")
    fixed |= success(0.9, 0.9, 1.0, steps=40 * k, evaluation="planning_tdm_valid")
    for seed in range(3):
        fixed[("planning_tdm_valid", 40 * k, seed)]["steps_to_success_over_oracle"] = 2.0
    bench(tmp_path / "pointmass_learning_tdm_short.json", fixed)
    adaptive = success(1.0, 1.0, 0.97, steps=60 * k, evaluation="planning_tdm_valid_adaptive")
    adaptive |= success(1.0, 1.0, 1.0, steps=100 * k, evaluation="planning_tdm_valid_adaptive")
    bench(tmp_path / "pointmass_planning_60k.json", adaptive)
    empty(tmp_path, rt.POINTMASS)
    return tmp_path


def test_glance_rows_take_the_fixed_planner_where_measured(pointmass: Path) -> None:
    rows = rt.glance_rows(pointmass)
    assert rows[0].startswith("| env steps | Planning TDM, validity check (tuning set;")
    assert rows[2] == "| 20k | 40% | 20% | 0% | 7% |"
    assert rows[3] == "| 40k | 93% | 60% | 0% | 10% |"
    assert rows[4] == "| 60k | 99% (adaptive horizon) | 90% | 0% | 50% |"


def test_learning_rows_show_the_mean_and_each_seed(pointmass: Path) -> None:
    rows = rt.learning_rows(pointmass)
    assert rows[2] == (
        "| Planning TDM, validity check, K = 4, T = 25 | 40% (70 / 20 / 30) "
        "| 93% (90 / 90 / 100) |  |  |  | 2.00 |"
    )
    assert rows[6] == "| TD3+HER | 7% (0 / 0 / 20) | 10% (10 / 0 / 20) | 50% |  | 50% |  |"


def test_learning_rows_read_a_planner_evaluated_again_once(pointmass: Path) -> None:
    again = success(0.9, 0.9, 1.0, steps=40_000, evaluation="planning_tdm_valid")
    for seed in range(3):
        again[("planning_tdm_valid", 40_000, seed)] |= {
            "steps_to_success_over_oracle": 2.0,
            "eval_wall_s": 60.0,
        }
    bench(pointmass / "pointmass_planning_40k_seed0.json", again)
    assert rt.learning_rows(pointmass)[2].startswith(
        "| Planning TDM, validity check, K = 4, T = 25 | 40% (70 / 20 / 30) | 93% (90 / 90 / 100) |"
    )


def test_the_pointmass_learning_table_has_one_maker_wherever_shown() -> None:
    makers = {t.doc: t.rows for t in rt.DOC_TABLES if t.rows is rt.learning_rows}
    assert sorted(makers) == ["docs/benchmarks.md", "docs/results.md", "docs/tdm.md"]


def test_planners_rows_per_policy_and_task(tmp_path: Path) -> None:
    runs: dict[str, dict[int, dict]] = {}  # file -> seed -> its run
    for _, learner, *files in rt.PLANNERS_40K:
        for evaluation, names in zip(("alone", "cem", "graph"), files):
            for name in names:
                for seed in range(3):
                    point = {"env_steps": 40_000}
                    run = runs.setdefault(name, {}).setdefault(
                        seed, {"learner": learner, "seed": seed, "checkpoints": [point]}
                    )
                    run["checkpoints"][0][f"test/{evaluation}"] = {"success_rate": 0.3 * seed}
                    run["checkpoints"][0][f"long/{evaluation}"] = {"success_rate": 0.5}
    for name, by_seed_run in runs.items():
        (tmp_path / name).write_text(json.dumps({"runs": list(by_seed_run.values())}))
    rows = rt.planners_rows(tmp_path)
    assert rows[2] == "| SB3 TD3+HER, test task | 0 / 30 / 60% | 0 / 30 / 60% | 0 / 30 / 60% |"
    assert rows[-1] == "| TDM, long family | 50 / 50 / 50% | 50 / 50 / 50% | 50 / 50 / 50% |"


# --- claims 2 and 3, and the runner's Figure 1 grid -------------------------------------


@pytest.fixture
def fig1(tmp_path: Path) -> Path:
    folder = tmp_path / "runs_fig1" / "pointmass_fig1"
    steps = [10_000, 20_000, 30_000, 40_000]
    rise = [[0.0, 0.0, 0.0], [0.5, 0.0, 0.5], [1.0, 0.9, 0.8], [1.0, 1.0, 0.9]]
    flat = [[0.0] * 3] * 4
    curves = {"planning_tdm_valid": rise, "planning_tdm": flat, "mf_tdm_short": flat}
    grid(folder, "tdm", curves | {"mf_tdm_long": flat}, steps)
    grid(folder, "tdm_long", {"mf_tdm_long": rise}, steps)
    grid(folder, "td3_her", {"td3_her": flat, "planning_td3_her_valid": rise}, steps)
    grid(folder, "mpc", {"mpc": flat}, steps)
    return tmp_path


def test_mpc_rows_per_seed(fig1: Path) -> None:
    rows = rt.mpc_rows(fig1)
    assert rows[2] == "| success at the end | 0 / 0 / 0% | 0 / 0 / 0% | 0 / 0 / 0% | 0 / 0 / 0% |"
    assert rows[4] == (
        "| final distance | 1.00 / 1.00 / 1.00 | 1.00 / 1.00 / 1.00 "
        "| 1.00 / 1.00 / 1.00 | 1.00 / 1.00 / 1.00 |"
    )


def test_fig1_rows_leave_step_counts_of_no_success_empty(fig1: Path) -> None:
    rows = rt.fig1_rows(fig1)
    assert rows[2] == (
        "| Planning TDM, validity check, K = 4, T = 25 | 50 / 0 / 50% | 100 / 90 / 80% "
        "| 100 / 100 / 90% | 2.00 / 2.00 / 1.90 |  |"
    )
    assert rows[4].startswith("| MF TDM long (max_tau 99, told the steps left) | 50 / 0 / 50% |")


def test_state_penalty_rows_without_and_with_the_check(fig1: Path) -> None:
    paper = success(0.14, 0.04, 0.62, steps=40_000, evaluation="planning_tdm")
    paper |= success(0.92, 0.9, 0.99, steps=40_000, evaluation="planning_tdm_valid")
    bench(fig1 / "pointmass_learning_tdm_short.json", paper)
    for seed, name in enumerate(rt.BUDGET):
        point = {"env_steps": 40_000}
        for task in ("test", "long"):
            point |= {
                f"{task}/cem": {"success_rate": 0.98},
                f"{task}/cem_valid": {"success_rate": 1.0},
            }
        run = {"learner": "tdm_short", "seed": seed, "checkpoints": [point]}
        (fig1 / name).write_text(json.dumps({"runs": [run]}))
    rows = rt.state_penalty_rows(fig1)
    assert rows[2].endswith("| 14 / 4 / 62% | 92 / 90 / 99% |")
    assert rows[3].endswith("| 0 / 0 / 0% | 100 / 100 / 90% |")
    assert rows[4].endswith("| 98 / 98 / 98% | 100 / 100 / 100% |")


def test_final_positions_rows_count_ends_per_seed(tmp_path: Path) -> None:
    def row(run: str, evaluation: str, ends: list[list[float]], rate: float) -> dict:
        under = sum(abs(x) <= 1 and -3 < y < 2 for x, y in ends)
        counts = {"under the bar": under, "above the bar": len(ends) - under}
        return dict(
            run=run, evaluation=evaluation, success_final=rate, ends=counts, end_positions=ends
        )

    rows = [
        row(f"mpc/ptp_Env-v0/seed{seed}", "mpc", [[0.0, -0.1], [0.5, -2.0]], 0.0)
        for seed in range(3)
    ]
    rows.append(row("true dynamics", "mpc_horizon15", [[0.0, -0.2]], 0.0))
    rows.append(row("true dynamics", "mpc_horizon50", [[0.0, 2.5]], 1.0))
    for _, prefix, evaluation in rt.ENDS[1:4]:
        rows.append(row(f"{prefix}ptp_Env-v0/seed0", evaluation, [[0.0, 2.5]], 1.0))
    (tmp_path / "pointmass_fig1_final_positions.json").write_text(json.dumps({"rows": rows}))
    table = rt.final_positions_rows(tmp_path)
    assert table[2] == "| MPC, learned ensemble | 2 / 2 / 2 | 1 / 1 / 1 | 0 / 0 / 0 | 0 / 0 / 0% |"
    assert table[6] == "| MPC, true dynamics, horizon 15 | 1 | 1 | 0 | 0% |"
    assert table[7] == "| MPC, true dynamics, horizon 50 | 0 | 0 | 1 | 100% |"


# --- claim 4 ------------------------------------------------------------------------


def test_sawyer_grid_rows_mean_and_seeds(tmp_path: Path) -> None:
    folder = tmp_path / "runs_sawyer" / "sawyer_fig1"
    steps = list(rt.SAWYER_STEPS)
    up = [[0.98, 0.0, 0.82]] + [[0.5, 0.5, 0.5]] * 4
    flat = [[0.0] * 3] * 5
    grid(folder, "tdm", {"planning_tdm": up, "mf_tdm_short": flat}, steps)
    grid(folder, "tdm_long", {"mf_tdm_long": flat}, steps)
    grid(folder, "td3_her", {"td3_her": flat, "planning_td3_her": flat}, steps)
    grid(folder, "mpc", {"mpc": flat}, steps)
    rows = rt.sawyer_grid_rows(tmp_path)
    assert rows[2] == "| Planning TDM, K = 4, T = 25 | 60% (98 / 0 / 82) | 50% | 50% | 50% | 50% |"
    assert rows[4] == "| MF TDM short, at any step | 0% | 0% | 0% | 0% | 0% |"


def test_sawyer_scripts_rows_alone_and_planned(tmp_path: Path) -> None:
    files: dict[str, Cells] = {}
    for _, cells in rt.SAWYER_SCRIPTS:
        for cell in (c for c in cells if c is not None):
            (name,) = cell.files
            files.setdefault(name, {})[(cell.evaluation, cell.steps, 0)] = {"success_rate": 0.5}
    for name, cells in files.items():
        bench(tmp_path / name, cells)
    rows = rt.sawyer_scripts_rows(tmp_path)
    assert rows[2] == "| TDM, dense reward, 500k (planner of commit 6e90ea5) | 50% | 50% |  |  |"
    assert rows[4].endswith("| 50% |  | 50% | 50% |")


# --- claims 5 and 6 ------------------------------------------------------------------


def test_image_rows_with_and_without_eq5_and_the_baselines(tmp_path: Path) -> None:
    with_eq5: Cells = {}
    without: Cells = {}
    for _, e in rt.IMAGE_PLANNERS:
        with_eq5 |= success(0.98, 0.98, 0.99, steps=100_000, evaluation=e)
        without |= success(0.85, 0.96, 0.9, steps=100_000, evaluation=e)
    bench(tmp_path / rt.WITH_EQ5[0], with_eq5)
    bench(tmp_path / rt.WITHOUT_EQ5[0], without)
    others: Cells = {}
    for e in ("mf_tdm_long", "td3_her", "ptp_value"):
        others |= success(0.85, 0.61, 0.39, steps=100_000, evaluation=e)
    bench(tmp_path / rt.OTHER_VAE[0], others)
    empty(tmp_path, rt.WITH_EQ5 + rt.WITHOUT_EQ5 + rt.OTHER_VAE)
    rows = rt.image_rows(tmp_path)
    assert (
        rows[4] == "| PTP: CEM from the graph's path, projected | 98 / 98 / 99% | 85 / 96 / 90% |"
    )
    assert rows[8] == "| MF TDM long (another Eq. 5 VAE) | 85 / 61 / 39% |  |"


def test_dynamics_weight_rows_per_weight(tmp_path: Path) -> None:
    run = {
        "held_out": {"kl": 7.7, "loss": 407.2},
        "latent_l1": {"spearman_vs_true_steps": 0.293, "median_by_true_steps": {"51-1000": 11.29}},
    }
    (tmp_path / "vae_dynamics_weight.json").write_text(json.dumps({"weights": {"1": run}}))
    assert rt.dynamics_weight_rows(tmp_path)[2] == "| 1 | 0.29 | 11.29 | 7.70 | 407 |"


def test_figure_2_grids_mean_and_seeds(tmp_path: Path) -> None:
    steps = [25_000, 50_000, 75_000, 100_000]
    tdm = {
        "ptp": [[0.0] * 3] * 4,
        "planning_no_projection": [[0.05, 0.0, 0.0]] + [[0.0] * 3] * 3,
        "ptp_graph": [[0.5, 0.45, 0.8]] + [[1.0] * 3] * 3,
        "graph_start_no_projection": [[0.0] * 3] * 4,
        "graph_latent": [[0.0] * 3] * 4,
        "graph_latent_calibrated": [[0.0] * 3] * 4,
        "mf_tdm_short": [[0.0] * 3] * 4,
    }
    td3 = {"td3_her": [[0.0] * 3] * 4, "ptp": [[0.0] * 3] * 3 + [[0.35, 0.4, 0.75]]}
    for experiment, make in (
        ("pointmass_fig2", rt.fig2_rows),
        ("pointmass_fig2_no_dynamics", rt.fig2_no_dynamics_rows),
        ("pointmass_fig2_latent_reward", rt.latent_grid_rows),
    ):
        folder = tmp_path / "runs_fig2" / experiment
        grid(folder, "tdm", tdm, steps)
        grid(folder, "td3_her", td3, steps)
        rows = make(tmp_path)
        assert rows[3] == "| the same without projection | 2% (5 / 0 / 0) | 0% | 0% | 0% |"
        assert rows[4] == (
            "| PTP: CEM from the graph's path, projected | 58% (50 / 45 / 80) "
            "| 100% | 100% | 100% |"
        )
        assert (
            rows[10]
            == "| TD3+HER planned by value, projected | 0% | 0% | 0% | 50% (35 / 40 / 75) |"
        )


def test_latent_rows_success_and_final_distance_per_seed(tmp_path: Path) -> None:
    cells: Cells = {}
    for _, e in rt.LATENT_EVALUATIONS:
        cells |= success(0.0, 0.01, 0.28, steps=100_000, evaluation=e, final_distance=4.5)
    bench(tmp_path / rt.LATENT[0], cells)
    empty(tmp_path, rt.LATENT)
    rows = rt.latent_rows(tmp_path)
    assert rows[2] == "| MF TDM short | 0% (4.50) | 1% (4.50) | 28% (4.50) |"


def test_train_task_rows_and_untrained_tdms(tmp_path: Path) -> None:
    for i, (_, name) in enumerate(rt.TRAIN_TASK):
        scores = {
            "success_rate": 0.5 + i / 10,
            "final_distance": 2.55,
            "mean_steps_to_success": 14.2,
        }
        bench(tmp_path / name, {("mf_tdm_short", 100_000, i): scores})
    untrained = {
        str(seed): {"success_rate": rate, "final_distance": 4.3, "mean_steps_to_success": 13.0}
        for seed, rate in ((0, 0.06), (1, 0.04))
    }
    (tmp_path / "ptp_untrained_tdm_short_s01_train_task.json").write_text(json.dumps(untrained))
    rows = rt.train_task_rows(tmp_path)
    assert rows[2] == "| latent reward, seed 0 | 50% | 2.55 | 14 |"
    assert rows[5] == "| untrained, seeds 0 / 1 | 6 / 4% | 4.30 / 4.30 | 13 / 13 |"


def test_step_count_and_distance_rows(tmp_path: Path) -> None:
    bins = dict(zip(rt.STEP_BINS, (5.6, 9.3, 9.8, 10.0, 8.8)))
    model = {
        "spearman_vs_true_steps": 0.123,
        "value_spearman_vs_true_steps": 0.587,
        "false_reach": 0.5,
        "recall": 0.8,
        "median_value_left_by_true_steps": bins,
    }
    result = {
        "latent_l1": {"median_by_true_steps": bins},
        "models": {k: model for _, k in rt.STEP_MODELS},
    }
    (tmp_path / "latent_step_counts.json").write_text(json.dumps(result))
    assert (
        rt.step_count_rows(tmp_path)[2] == "| latent-reward TDM, seed 0 | 0.12 | 0.59 | 50% | 80% |"
    )
    assert rt.distance_by_steps_rows(tmp_path)[2] == (
        "| latent L1 distance (Eq. 4's reward) | 5.6 | 9.3 | 9.8 | 10.0 | 8.8 |"
    )


# --- tuning budgets ------------------------------------------------------------------


def tuning(folder: Path, methods: tuple, steps: int) -> None:
    """One seed-0 run per learner and setting of ``methods``: success 1 in the grid's
    setting, 0 in the others."""
    by_run: dict[str, list[dict]] = {}
    for _, learner, evaluation, settings in methods:
        for i, setting in enumerate(settings):
            row = {"env_steps": steps, "evaluation": evaluation, "success_final": float(i == 0)}
            by_run.setdefault(f"{learner}_{setting}", []).append(row | {"final_distance": 0.06 + i})
    for learner, rows in by_run.items():
        runner(folder, learner, 0, rows)


def test_pointmass_and_sawyer_tuning_rows(tmp_path: Path) -> None:
    tuning(tmp_path / "runs_tune_pointmass" / "pointmass_fig1_tuning", rt.POINTMASS_TUNING, 40_000)
    rows = rt.pointmass_tuning_rows(tmp_path)
    assert rows[2].endswith("| reward scale 1, lr 1e-3 (the grid's) | 100% (0.06) |")
    assert rows[3] == "|  | reward scale 10, lr 1e-3 | 0% (1.06) |"
    assert rows[-1] == "|  | horizon 30, lr 3e-4 | 0% (3.06) |"
    tuning(tmp_path / "runs_tune_sawyer" / "sawyer_fig1_tuning", rt.SAWYER_TUNING, 100_000)
    rows = rt.sawyer_tuning_rows(tmp_path)
    assert rows[2].endswith("| reward scale 10, lr 1e-3 (the grid's) | 100% (0.06) |")


def test_image_tuning_rows_take_the_grid_seed_0_as_its_setting(tmp_path: Path) -> None:
    root = tmp_path / "runs_fig2"
    steps = (50_000, 100_000)
    tdm = ("ptp", "mf_tdm_short", "graph_latent_calibrated", "ptp_graph")
    for experiment in ("pointmass_fig2", "pointmass_fig2_latent_reward"):
        for seed, rate in ((0, 0.1), (1, 0.5)):  # the grid's seed 0 is the budget's
            for learner, evaluations in (("tdm", tdm), ("td3_her", ("td3_her", "ptp"))):
                rows = [
                    {"env_steps": s, "evaluation": e, "success_final": rate}
                    for s in steps
                    for e in evaluations
                ]
                runner(root / experiment, learner, seed, rows)
    for _, _, _, tuned, learner, evaluations in rt.IMAGE_TUNING:
        for setting in rt.SCALES_LRS[1:]:
            rows = [
                {"env_steps": s, "evaluation": e, "success_final": 0.0}
                for s in steps
                for e in evaluations
            ]
            runner(root / tuned, f"{learner}_{setting}", 0, rows)
    rows = rt.image_tuning_rows(tmp_path)
    assert rows[2].endswith("| reward scale 1, lr 1e-3 (the grid's) | 10 / 10% | 10 / 10% |")
    assert rows[3] == "|  | reward scale 10, lr 1e-3 | 0 / 0% | 0 / 0% |"
    assert rows[10].endswith("| 10 / 10 / 10 / 10% | 10 / 10 / 10 / 10% |")
