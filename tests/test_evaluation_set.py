"""The evaluation set's script (benchmarks/evaluation_set.py): the maze's path lengths,
the far pairs it draws, the intervals and the table the docs take from its files."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from doc_tables import markers, with_table  # noqa: E402
from evaluation_set import claimed, path_cells, summary_rows, table_rows, target_rows, wilson  # noqa: E402

#: a 3 x 3 free room with a wall stub: 1 is a wall
MAZE = np.array(
    [
        [1, 1, 1, 1, 1],
        [1, 0, 1, 0, 1],
        [1, 0, 1, 0, 1],
        [1, 0, 0, 0, 1],
        [1, 1, 1, 1, 1],
    ]
)


def test_path_cells_go_round_walls() -> None:
    steps = path_cells(MAZE, (1, 1))
    assert steps[(1, 1)] == 0
    assert steps[(3, 1)] == 2
    assert steps[(1, 3)] == 6  # two cells apart as the crow flies, six by path
    assert set(steps) == {tuple(cell) for cell in np.argwhere(MAZE == 0)}


@pytest.mark.parametrize(("successes", "n"), [(0, 20), (10, 20), (20, 20), (57, 300)])
def test_wilson_interval_holds_the_rate_and_stays_in_0_1(successes: int, n: int) -> None:
    low, high = wilson(successes, n)
    assert 0.0 <= low <= successes / n <= high <= 1.0
    assert high - low < 0.5 if n >= 20 else True
    assert wilson(successes * 4, n * 4)[1] - wilson(successes * 4, n * 4)[0] < high - low


def test_wilson_interval_of_known_values() -> None:
    # 0 of 20: [0, 0.161]; 10 of 20: [0.299, 0.701] (Wilson, z = 1.96)
    np.testing.assert_allclose(wilson(0, 20), (0.0, 0.1611), atol=1e-3)
    np.testing.assert_allclose(wilson(10, 20), (0.2993, 0.7007), atol=1e-3)


def write_cell(
    root: Path,
    maze: str,
    model: str,
    seed: int,
    preset: str,
    task: str,
    successes: int,
    episodes: int,
) -> None:
    """One evaluation cell's file, as ``evaluation_set.py run`` writes it."""
    path = root / maze / model / f"seed{seed}"
    path.mkdir(parents=True, exist_ok=True)
    row = dict(
        maze=maze,
        model=model,
        seed=seed,
        preset=preset,
        task=task,
        successes=successes,
        episodes=episodes,
    )
    (path / f"{preset}_{task}.json").write_text(json.dumps(row))


def test_table_pools_seeds_per_group(tmp_path: Path) -> None:
    def cell(seed: int, preset: str, task: str, successes: int, episodes: int) -> None:
        write_cell(
            tmp_path,
            "PointMaze_Medium-v3",
            "tdm_max_tau_25",
            seed,
            preset,
            task,
            successes,
            episodes,
        )

    cell(0, "alone", "pair0", 5, 20)
    cell(0, "alone", "pair1", 15, 20)
    cell(1, "alone", "pair0", 20, 20)
    cell(0, "cem", "random", 90, 100)
    rows = table_rows(tmp_path)
    # seed 0: 20 of 40 far-pair episodes, seed 1: 20 of 20; pooled 40 of 60, [0.54, 0.77]
    assert rows[2] == (
        "| PointMaze_Medium | tdm_max_tau_25 | alone "
        "| 50 / 100 / -% | 67% [54, 77] (60 ep.) | - | - |"
    )
    assert rows[3] == (
        "| PointMaze_Medium | tdm_max_tau_25 | cem | - | - | 90 / - / -% | 90% [83, 94] (100 ep.) |"
    )
    assert len(rows) == 4


def test_with_table_replaces_only_between_its_markers() -> None:
    begin, end = markers("x")
    other_begin, other_end = markers("y")
    doc = f"intro\n{begin}\nold\n{end}\n{other_begin}\nkept\n{other_end}\n"
    assert with_table(doc, "x", ["| a |", "| b |"]) == (
        f"intro\n{begin}\n| a |\n| b |\n{end}\n{other_begin}\nkept\n{other_end}\n"
    )
    with pytest.raises(ValueError, match="lines to put table 'z' between"):
        with_table(doc, "z", ["| a |"])


def test_a_run_held_by_a_live_process_is_skipped_and_a_dead_ones_taken_over(
    tmp_path: Path,
) -> None:
    import os

    folder = tmp_path / "run"
    with claimed(folder) as ours:
        assert ours and (folder / "claim.pid").read_text() == str(os.getpid())
    assert not (folder / "claim.pid").exists()  # released
    (folder / "claim.pid").write_text(str(os.getppid()))  # a live process holds it
    with claimed(folder) as ours:
        assert not ours
    assert (folder / "claim.pid").read_text() == str(os.getppid())  # left alone
    (folder / "claim.pid").write_text("999999999")  # no such process
    with claimed(folder) as ours:
        assert ours


def test_summary_pools_far_and_random_pairs_per_preset(tmp_path: Path) -> None:
    def cell(seed: int, preset: str, task: str, successes: int, episodes: int) -> None:
        write_cell(
            tmp_path,
            "PointMaze_Large-v3",
            "sac_her_sparse",
            seed,
            preset,
            task,
            successes,
            episodes,
        )

    cell(0, "alone", "pair0", 2, 20)
    cell(1, "alone", "pair0", 6, 20)
    cell(0, "alone", "random", 25, 100)
    cell(0, "graph", "pair0", 20, 20)
    assert summary_rows(tmp_path) == [
        "| maze | model | alone | cem | graph | paper |",
        "| --- | --- | --- | --- | --- | --- |",
        "| PointMaze_Large | sac_her_sparse | 20% / 25% (2) | - | 100% / - (1) | - |",
    ]


def test_targets_compare_each_preset_with_the_policy_alone_on_shared_seeds(
    tmp_path: Path,
) -> None:
    def cell(seed: int, preset: str, task: str, successes: int) -> None:
        write_cell(
            tmp_path, "PointMaze_Medium-v3", "tdm_max_tau_25", seed, preset, task, successes, 100
        )

    cell(0, "alone", "pair0", 20)
    cell(1, "alone", "pair0", 90)  # seed 1 has no planner cell: left out of the comparison
    cell(0, "graph", "pair0", 95)
    cell(0, "cem", "pair0", 25)
    cell(0, "alone", "random", 50)
    cell(0, "graph", "random", 70)
    rows = target_rows(tmp_path)
    assert rows[2:] == [
        "| PointMaze_Medium | tdm_max_tau_25 | cem | far | 0 | 20% | 25% | tie | - | - |",
        "| PointMaze_Medium | tdm_max_tau_25 | graph | far | 0 | 20% | 95% | above | met | met |",
        "| PointMaze_Medium | tdm_max_tau_25 | graph | random | 0 | 50% | 70% | above "
        "| missed | - |",
    ]
