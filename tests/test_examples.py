"""The example scripts run end to end on tiny budgets and write what they announce."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import matplotlib.image
import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow  # about 30 s alone: every stage of the image pipeline
def test_ptp_pipeline_runs_end_to_end_and_writes_its_outputs(tmp_path: Path) -> None:
    """Every stage on a tiny budget (1100 TDM steps: 100 gradient steps after the
    warm-up, far too few to learn); what it prints exists, and the pictures are drawn."""
    out = tmp_path / "pipeline"
    result = subprocess.run(
        [
            sys.executable,
            str(REPO / "examples" / "ptp_pipeline.py"),
            *("--samples", "300", "--epochs", "1", "--steps", "1100", "--episodes", "1"),
            *("--out", str(out)),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    announced = [Path(line.strip()) for line in result.stdout.splitlines() if str(out) in line]
    assert sorted(path.name for path in announced) == sorted(
        [
            "vae_data.npy",
            "vae.pt",
            "tdm_latent.zip",
            "tensorboard",
            "reconstructions.png",
            "latents_by_position.png",
            "planned_subgoals.png",
        ]
    ), result.stdout
    for path in announced:
        assert path.exists(), path
        if path.suffix == ".png":
            assert matplotlib.image.imread(path).std() > 0.01, path
    for method in (
        "TDM alone",
        "PTP from the latent prior",
        "PTP from the graph's path",
        "the same CEM without projection",
        "PTP from a flow of the seen latents",
    ):
        assert f"  {method}" in result.stdout


@pytest.mark.slow  # about 35 s of CPU: four evaluations and up to five pictured episodes
def test_main_job_writes_its_figures_with_provenance(tmp_path: Path) -> None:
    """The README's first command on a tiny budget (a TDM of 300 steps, one episode per
    evaluation): its results file holds every success it printed, with provenance."""
    import json

    out = tmp_path / "main_job"
    result = subprocess.run(
        [
            sys.executable,
            str(REPO / "examples" / "main_job.py"),
            *("--steps", "300", "--episodes", "1", "--threads", "1", "--out", str(out)),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    results = json.loads((out / "results.json").read_text())
    assert set(results["success"]) == {"mf_tdm_short", "paper", "cem", "graph"}
    for name in ("paper", "cem", "graph"):
        assert results["plan_ms"][name] > 0
    assert {"commit", "command", "packages", "date"} <= set(results["provenance"])
    assert "torch" in results["provenance"]["packages"]
    assert matplotlib.image.imread(out / "planned_episode.png").shape[-1] in (3, 4)
    assert f"success {results['success']['cem']:.0%}" in result.stdout
