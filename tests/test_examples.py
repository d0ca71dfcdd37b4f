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
    ):
        assert f"  {method}" in result.stdout
