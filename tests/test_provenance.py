"""What a result file records of where it comes from (sb3_ptp/common/provenance.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from sb3_ptp.common.provenance import provenance

ROOT = Path(__file__).resolve().parents[1]


def test_provenance_names_the_checkout_packages_and_date() -> None:
    record = provenance(["benchmarks/x.py", "--out", "y.json"])
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert record["commit"] == head.stdout.strip()
    assert isinstance(record["dirty"], bool)
    assert record["command"] == "benchmarks/x.py --out y.json"
    assert record["packages"]["torch"] and record["packages"]["python"].startswith("3.")
    assert record["date"].endswith("+00:00")


def test_a_long_run_records_the_commit_its_code_came_from(monkeypatch) -> None:
    """A process that imported its code at one commit and writes after the checkout moved
    on records the commit it runs, and where the checkout has gone."""
    from sb3_ptp.common import provenance as module

    monkeypatch.setattr(module, "CHECKOUT_AT_IMPORT", {"commit": "a" * 40, "dirty": False})
    record = module.provenance(["x.py"])
    assert record["commit"] == "a" * 40 and record["dirty"] is False
    assert record["commit_at_write"] == module._git("rev-parse", "HEAD")


def test_a_module_run_records_python_dash_m(tmp_path: Path) -> None:
    """``python -m package`` records that, not the path of the package's ``__main__.py``."""
    package = tmp_path / "tiny_main"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "__main__.py").write_text(
        "import json\nfrom sb3_ptp.common.provenance import provenance\n"
        "print(json.dumps(provenance()))\n"
    )
    done = subprocess.run(
        [sys.executable, "-m", "tiny_main", "run", "grid.yml"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
    )
    assert json.loads(done.stdout)["command"] == "python -m tiny_main run grid.yml"
