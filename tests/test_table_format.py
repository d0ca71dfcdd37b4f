"""The reader and the cell formatting that the docs' generated tables share
(``benchmarks/table_format.py``), on small result files written here."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import table_format as tf  # noqa: E402


def learning_file(path: Path, learner: str, seed: int, steps: int, **evaluations: dict) -> Path:
    """A learning file of one run and one checkpoint, trained in 100 s."""
    point = {"env_steps": steps, "train_wall_s": 100.0, **evaluations}
    runs = [{"learner": learner, "seed": seed, "checkpoints": [point]}]
    path.write_text(json.dumps({"settings": {}, "runs": runs}))
    return path


def test_checkpoint_scores_key_each_cell_and_skip_what_is_not_scores(tmp_path: Path) -> None:
    path = learning_file(
        tmp_path / "a.json",
        "tdm",
        1,
        40000,
        alone={"success_rate": 0.5},
        timings={"plan_ms": 3.0},
        **{"test/cem": {"success_rate": 1.0}},
    )
    scores = tf.checkpoint_scores([path])
    assert scores == {
        ("tdm", "alone", 40000): {1: {"success_rate": 0.5, "train_wall_s": 100.0}},
        ("tdm", "test/cem", 40000): {1: {"success_rate": 1.0, "train_wall_s": 100.0}},
    }


def test_checkpoint_scores_read_a_cell_evaluated_again_once(tmp_path: Path) -> None:
    first = learning_file(
        tmp_path / "a.json", "tdm", 0, 40000, alone={"success_rate": 0.9, "eval_wall_s": 5.0}
    )
    again = learning_file(
        tmp_path / "b.json", "tdm", 0, 40000, alone={"success_rate": 0.9, "eval_wall_s": 7.0}
    )
    (cell,) = tf.checkpoint_scores([first, again]).values()
    assert cell == {0: {"success_rate": 0.9, "eval_wall_s": 5.0, "train_wall_s": 100.0}}


def test_checkpoint_scores_refuse_two_files_that_disagree(tmp_path: Path) -> None:
    one = learning_file(tmp_path / "one.json", "tdm", 0, 40000, alone={"success_rate": 0.5})
    two = learning_file(tmp_path / "two.json", "tdm", 0, 40000, alone={"success_rate": 0.6})
    with pytest.raises(ValueError, match="two.json: tdm alone at 40000 seed 0 differs"):
        tf.checkpoint_scores([one, two])


def test_seeds_of_find_the_one_learner_that_ran_an_evaluation(tmp_path: Path) -> None:
    tdm = learning_file(tmp_path / "tdm.json", "tdm", 0, 100, mf={"success_rate": 0.2})
    td3 = learning_file(tmp_path / "td3.json", "td3_her", 1, 100, mf={"success_rate": 0.3})
    scores = tf.checkpoint_scores([tdm])
    assert tf.seeds_of(scores, "mf", 100) == {0: {"success_rate": 0.2, "train_wall_s": 100.0}}
    with pytest.raises(KeyError, match="0 learners ran 'mf' at 200"):
        tf.seeds_of(scores, "mf", 200)
    with pytest.raises(KeyError, match="2 learners ran 'mf' at 100"):
        tf.seeds_of(tf.checkpoint_scores([tdm, td3]), "mf", 100)


def test_cells_show_each_seed_or_the_mean_and_the_seeds() -> None:
    assert tf.joined([0.4, "n/a", None], scale=100) == "40 / n/a / -"
    assert tf.rates([0.4, 0.0, 0.35]) == "40 / 0 / 35%"
    assert tf.rates([0.4, None]) == "40 / -%"
    assert tf.rates([]) == ""
    assert tf.mean_rate([0.4, None, 0.2]) == "30%"
    assert tf.mean_rates([0.4, 0.0, 0.35]) == "25% (40 / 0 / 35)"
    assert tf.mean_rates([0.0, 0.0, 0.0]) == "0%"
    assert tf.mean_rates([None]) == ""
    assert tf.numbers([2.944, 3.0, None]) == "2.94 / 3.00 / -"
    assert tf.numbers([None, None]) == ""
    assert tf.mean_number([0.1, 0.2, None]) == "0.15"
    assert tf.mean_number([None]) == ""
    assert tf.kilo(40000) == "40k"


def test_markdown_table_lines() -> None:
    assert tf.markdown(["a", "b"], [["1", "2"]]) == ["| a | b |", "| --- | --- |", "| 1 | 2 |"]
