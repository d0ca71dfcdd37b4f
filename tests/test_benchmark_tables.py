"""The row functions of ``benchmarks/benchmark_tables.py`` (the tables of
docs/benchmarks.md) on small result files written here."""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import benchmark_tables as tables  # noqa: E402


def write(path: Path, content: dict) -> Path:
    """``content`` as JSON in ``path``."""
    path.write_text(json.dumps(content))
    return path


def learning_file(
    path: Path, learner: str, seeds: dict[int, dict[int, dict[str, dict]]], wall: float = 100.0
) -> Path:
    """A learning-benchmark file: per seed, per env steps, each evaluation's scores."""
    runs = [
        {
            "learner": learner,
            "seed": seed,
            "checkpoints": [
                {"env_steps": steps, "train_wall_s": wall * (seed + 1), **evaluations}
                for steps, evaluations in points.items()
            ],
        }
        for seed, points in seeds.items()
    ]
    return write(path, {"settings": {}, "runs": runs})


def success(rate: float, **more: float | None) -> dict:
    """One evaluation's scores."""
    return {"success_rate": rate, "n_episodes": 100, **more}


def test_env_throughput_rows_order_pointmass_first_and_give_the_physics_limit(tmp_path) -> None:
    path = write(
        tmp_path / "env.json",
        {
            "envs": {
                "ptp/SawyerPushAndReach-v0": {
                    "env_steps_per_s": 682.0,
                    "renderer_48x48_frames_per_s": 96.0,
                    "env_steps_per_s_limit": 859.6,
                    "fraction_of_physics_limit": 0.7934,
                },
                "ptp/PointmassUWall-v0": {
                    "env_steps_per_s": 64651.6,
                    "renderer_48x48_frames_per_s": 2884.5,
                },
            }
        },
    )
    rows = tables.env_throughput_rows([path])
    assert rows[2] == "| `ptp/PointmassUWall-v0` | 64,652 | 2,884 |  |  | `env.json` |"
    assert rows[3] == "| `ptp/SawyerPushAndReach-v0` | 682 | 96 | 860 | 0.79 | `env.json` |"


def throughput_file(path: Path, rounds: list[float], speedup: float) -> Path:
    """A ``tdm_throughput.py`` file with the TDM rounds' speedups ``rounds``."""
    return write(
        path,
        {
            "settings": {"n_envs": 1, "steps": 400, "rounds": len(rounds)},
            "median_steps_per_s": {"TDM": 123.4, "TDM (autograd)": 101.2, "TD3+HER": 84.0},
            "round_speedups": {"TDM": rounds, "TDM (autograd)": [1.2] * len(rounds)},
            "speedup": speedup,
            "autograd_speedup": 1.24,
        },
    )


def test_tdm_throughput_rows_give_each_run_and_the_pooled_rounds(tmp_path) -> None:
    first = throughput_file(tmp_path / "a.json", [1.4, 1.6], 1.5)
    second = throughput_file(tmp_path / "b.json", [1.2, 1.8, 2.0], 1.8)
    rows = tables.tdm_throughput_rows([first, second])
    assert rows[2] == (
        "| 1 | 400 x 2 | 123 | 101 | 84 | **1.50x** (1.40-1.60) | 1.24x | `a.json` |"
    )
    assert rows[-1] == (
        "| 1 | the 2 runs' 5 rounds | | | | **1.60x** (60% of rounds >= 1.5x) | 1.20x | |"
    )


def test_envs_rows_give_each_planner_per_seed_with_its_mean(tmp_path) -> None:
    trained = learning_file(
        tmp_path / "learn.json",
        "tdm_short",
        {seed: {40000: {"mf_tdm_short": success(0.0)}} for seed in (0, 1)},
    )
    planned = learning_file(
        tmp_path / "plan.json",
        "tdm_short",
        {
            0: {40000: {"test/cem_valid": success(1.0), "test/graph": success(0.9)}},
            1: {40000: {"test/cem_valid": success(0.5), "test/graph": success(0.7)}},
        },
    )
    rows = tables.envs_rows({8: (trained, planned)})
    assert rows[2] == "| 8 | 0 / 0% | 100 / 50% | 75% | 90 / 70% | 80% | 100 / 200 |"


def test_grid_rows_give_means_seeds_and_gaps(tmp_path) -> None:
    path = learning_file(
        tmp_path / "grid.json",
        "tdm_long",
        {
            0: {20000: {"mf": success(0.2, ratio=1.9)}, 40000: {"mf": success(0.6, ratio=1.5)}},
            1: {20000: {"mf": success(0.0, ratio=None)}},
        },
    )
    rows = [("tdm_long", "mf", "MF TDM long")]
    assert tables.grid_rows([path], rows, (20000, 40000)) == [
        "| success_rate (%) | 20k | 40k |",
        "| --- | --- | --- |",
        "| MF TDM long | 10 (20 / 0) | 60 (60 / -) |",
    ]
    steps = tables.grid_rows([path], rows, (20000, 40000), "ratio")
    assert steps[2] == "| MF TDM long | 1.90 (1.90 / n/a) | 1.50 (1.50 / -) |"


def test_grid_rows_with_one_seed_give_the_value_alone(tmp_path) -> None:
    path = learning_file(tmp_path / "one.json", "td3_her", {0: {50000: {"td3": success(0.25)}}})
    rows = tables.grid_rows([path], [("td3_her", "td3", "TD3+HER")], (50000, 100000))
    assert rows[2] == "| TD3+HER | 25 | - |"


def test_final_rows_give_the_sawyer_distances(tmp_path) -> None:
    scores = success(
        0.96,
        final_hand_distance=0.004,
        final_puck_distance=0.031,
        mean_steps_to_success=95.17,
        **{"final_is_success_0.12": 0.98},
    )
    path = learning_file(tmp_path / "final.json", "tdm_short", {0: {500000: {"plan": scores}}})
    rows = tables.final_rows([path], [("tdm_short", "plan", 500000, "Planning TDM")])
    assert rows[2] == "| Planning TDM | 500k | 100 | 96% | 0.00 | 0.03 | 98% | 95 | 100 |"


def test_series_rows_give_every_checkpoint_and_the_best(tmp_path) -> None:
    points = {
        steps: {"alone": success(rate, final_puck_distance=puck)}
        for steps, rate, puck in ((25000, 0.0, 0.32), (50000, 0.7, 0.05), (75000, 0.02, 0.25))
    }
    path = learning_file(tmp_path / "series.json", "sac_her", {0: points})
    rows = tables.series_rows([path], [("sac_her", "alone", "SAC+HER")])
    assert rows[2] == "| SAC+HER | 25k to 75k, every 25k | 0 70 2 | 70% at 50k | 0.25 |"
    never = learning_file(
        tmp_path / "never.json",
        "td3_her",
        {0: {s: {"alone": success(0.0, final_puck_distance=0.32)} for s in (25000, 50000)}},
    )
    assert tables.series_rows([never], [("td3_her", "alone", "TD3+HER")])[2].endswith(
        "| 0 0 | none | 0.32 |"
    )


def test_pixel_rows_put_each_evaluation_in_its_column(tmp_path) -> None:
    path = learning_file(
        tmp_path / "ptp.json",
        "tdm_short",
        {
            0: {100000: {"graph_calibrated": success(0.99), "mf_tdm_short": success(0.0)}},
            1: {100000: {"graph_calibrated": success(0.98)}},
        },
    )
    rows = tables.pixel_rows([("Eq. 5 weight 1", [path])])
    assert rows[2] == "| Eq. 5 weight 1 | 99 / 98% | - | - | - | - | 0 / -% |"


def test_latent_costs_rows_give_each_cost_against_its_floor(tmp_path) -> None:
    step = {
        "bare_s": 0.0005,
        "bare_plus_encode_s": 0.00118,
        "wrapper_s": 0.00144,
        "wrapper_over_floor": 1.165,
        "wrapper_over_floor_range": [1.081, 1.295],
    }
    path = write(
        tmp_path / "costs.json",
        {
            "vae_images_per_s": 1444.8,
            "step": step,
            "vec_step": {**step, "n_envs": 4},
            "planning": {
                "plan_s": 1.5,
                "project_s": 1.02,
                "value_s": 0.57,
                "projected_candidates_per_plan": 4800.0,
                "plan_over_floor": 0.94,
            },
        },
    )
    rows = tables.latent_costs_rows(path)
    assert rows[2] == (
        "| `LatentGoalWrapper`'s env step (1 env) | 1.44 ms | 1.18 ms (bare step 0.50 ms "
        "+ one encoder forward) | **1.17x** (1.08-1.29) |"
    )
    assert rows[4] == (
        "| PTP replanning (4,800 projected candidates) | 1.50 s | 1.59 s (projections 1.02 s "
        "+ value calls 0.57 s) | **0.94x** |"
    )
    assert rows[5] == "| VAE training (48x48) | 1,445 images/s | | |"


def test_planning_latency_rows_give_the_medians_and_their_ratio(tmp_path) -> None:
    path = write(
        tmp_path / "latency.json",
        {
            "median_replanning_ms": 342.6,
            "median_floor_ms": 343.5,
            "median_ratio": 0.994,
            "target_ratio": 1.2,
        },
    )
    assert tables.planning_latency_rows(path)[2] == "| 343 ms | 344 ms | 0.99x | <= 1.2x |"


def test_every_table_has_its_own_name() -> None:
    names = [table.name for table in tables.DOC_TABLES]
    assert len(names) == len(set(names))


def test_runner_scaling_and_startup_rows_give_each_configuration_and_commit(tmp_path) -> None:
    scaling = write(
        tmp_path / "scaling.json",
        {
            "configurations": [
                {
                    "configuration": "local, 2 workers, 1 seed",
                    "runs": 2,
                    "wall_s": 81.21,
                    "runs_own_s": 119.2,
                    "runs_at_a_time": 1.4678,
                }
            ]
        },
    )
    assert tables.runner_scaling_rows(scaling)[2:] == [
        "| local, 2 workers, 1 seed | 2 | 81 s | 119 s | 1.47 |"
    ]
    startup = write(
        tmp_path / "startup.json",
        {
            "repeats": 2,
            "rows": [
                {
                    "commit": "abc1234",
                    "command": "import sb3_ptp",
                    "median_s": 3.25,
                    "wall_s": [3.2, 3.3],
                }
            ],
        },
    )
    assert tables.runner_startup_rows(startup) == [
        "| commit | command | median of 2 | each run |",
        "| --- | --- | --- | --- |",
        "| abc1234 | `import sb3_ptp` | 3.2 s | 3.2 / 3.3 |",
    ]


def test_demo_rows_give_each_planner_its_success_and_plan_time(tmp_path) -> None:
    demo = write(
        tmp_path / "demo.json",
        {
            "settings": {"steps": 20000},
            "test_episodes": 20,
            "train_s": 83.3,
            "success": {"mf_tdm_short": 0.0, "graph": 0.95},
            "plan_ms": {"graph": 22.9},
        },
    )
    assert tables.demo_rows(demo) == [
        "| 20k-step TDM, 20 test episodes, trained in 83 s | success | ms per plan |",
        "| --- | --- | --- |",
        "| the TDM alone | 0% | - |",
        "| graph search (default) | 95% | 23 |",
    ]


def test_vae_projection_rows_give_each_vae_its_medians(tmp_path) -> None:
    def median(value: float) -> dict[str, float]:
        return {"p10": 0.0, "p50": value, "p90": 9.0}

    vae = {
        "neighbour_latent_distance": median(0.394),
        "round_trip_distance": median(0.208),
        "round_trip_keeps_its_frame": 0.717,
        "prior_draws_to_manifold_by_projections": {
            n: median(v) for n, v in (("0", 2.349), ("1", 2.343), ("2", 1.0), ("3", 2.344))
        },
        "perturbed_to_manifold": {"0.3": {"before": median(0.787), "projected": median(0.259)}},
    }
    path = write(tmp_path / "projection.json", {"vaes": {"outputs/ptp16/vae": vae}})
    rows = tables.vae_projection_rows(path)
    assert rows[0].startswith("| VAE | neighbouring frames' latents apart |")
    assert rows[2] == (
        "| 50k samples, 10 epochs (the benchmarks' budget), `outputs/ptp16/vae` | 0.39 | 0.21 "
        "| 72% | 2.35, 2.34, 2.34 | 0.79, 0.26 |"
    )


def test_runner_cost_rows_sum_each_grids_training_and_evaluations(tmp_path) -> None:
    grid = tmp_path / "pointmass_fig2"
    for seed, (train, evals) in enumerate(((1000.0, (100.0, 300.0)), (2600.0, (200.0, 0.0)))):
        run = grid / "tdm" / "ptp_Env-v0" / f"seed{seed}"
        run.mkdir(parents=True)
        write(run / "state.json", {"env_steps": 100, "train_wall_s": train})
        lines = ["env_steps,evaluation,eval_wall_s"]
        lines += [f"50,{name},{s}" for name, s in zip(("mf", "ptp_graph"), evals)]
        (run / "evaluations.csv").write_text("\n".join(lines) + "\n")
    rows = tables.runner_cost_rows([grid])
    assert rows[0] == (
        "| grid | runs | training s per run | evaluation s per run "
        "| costliest evaluation (one point) | hours of one core, all runs |"
    )
    assert rows[2] == (
        "| `pointmass_fig2` | 2 | 1,000-2,600 | 200-400 | `ptp_graph`, up to 300 s | 1.2 |"
    )
