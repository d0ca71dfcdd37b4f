"""The learning benchmarks' guards: against overwriting checkpoints they have no record
of, and against resuming or evaluating runs under other settings (another VAE)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from pointmass_learning import check_unrecorded_checkpoints, mismatched_settings  # noqa: E402


def test_refuses_to_overwrite_a_checkpoint_the_json_does_not_name(tmp_path: Path) -> None:
    saved = tmp_path / "tdm_short_seed2_100000.zip"
    saved.write_bytes(b"a model")
    with pytest.raises(ValueError, match="tdm_short_seed2_100000.zip exists.*overwrite"):
        check_unrecorded_checkpoints(str(tmp_path), "tdm_short", 2, None)
    other_record = {"checkpoints": [{"env_steps": 100, "model": str(tmp_path / "x.zip")}]}
    with pytest.raises(ValueError, match="--reevaluate"):
        check_unrecorded_checkpoints(str(tmp_path), "tdm_short", 2, other_record)
    assert saved.read_bytes() == b"a model"


def test_lets_a_recorded_run_resume_and_other_runs_start(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    saved = tmp_path / "tdm_short_seed2_100000.zip"
    saved.write_bytes(b"a model")
    record = {"checkpoints": [{"env_steps": 50000}, {"env_steps": 100000, "model": str(saved)}]}
    check_unrecorded_checkpoints(str(tmp_path), "tdm_short", 2, record)
    monkeypatch.chdir(tmp_path.parent)  # the same folder spelled relative to the cwd
    check_unrecorded_checkpoints(tmp_path.name, "tdm_short", 2, record)
    check_unrecorded_checkpoints(tmp_path.name, "tdm_short", 1, None)  # another seed
    check_unrecorded_checkpoints(tmp_path.name, "tdm_long", 2, None)  # another learner
    check_unrecorded_checkpoints(None, "tdm_short", 2, None)  # nothing saved


def test_settings_that_must_agree_are_compared_where_both_record_them() -> None:
    recorded = {"vae_sha256": "abc", "latent_reward": "state", "episodes": 100}
    checked = ("vae_sha256", "latent_reward")
    assert mismatched_settings(recorded, {**recorded, "episodes": 50}, checked, "x.json") is None
    why = mismatched_settings(recorded, {**recorded, "vae_sha256": "def"}, checked, "x.json")
    assert why == "x.json was made with vae_sha256='abc', not 'def'"
    # a JSON written before the VAE was recorded cannot be checked, and is not refused
    assert mismatched_settings({"episodes": 100}, recorded, checked, "x.json") is None
