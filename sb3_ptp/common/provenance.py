"""Where a result comes from: the commit, the command, the package versions and the date,
recorded in every result file so that a figure can be traced to what produced it."""

from __future__ import annotations

import datetime
import importlib.metadata
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

#: the distributions whose versions a result records (those not installed are left out)
PACKAGES = (
    "sb3-ptp",
    "torch",
    "numpy",
    "gymnasium",
    "stable-baselines3",
    "mujoco",
    "gymnasium-robotics",
)


def _git(*args: str) -> str | None:
    """The output of a git command in this package's checkout (None outside one)."""
    try:
        done = subprocess.run(
            ["git", *args],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip()


def package_versions() -> dict[str, str]:
    """Python's version and that of each installed distribution of :data:`PACKAGES`."""
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return versions


def this_command() -> list[str]:
    """This process's command line; ``python -m package ...`` where it was run as a module
    (``sys.argv[0]`` is then the path of the package's ``__main__.py``, in the workers it
    spawns too)."""
    script = Path(sys.argv[0]) if sys.argv and sys.argv[0] else None
    if script is None or script.name != "__main__.py":
        return list(sys.argv)
    package, folder = [], script.resolve().parent
    while (folder / "__init__.py").exists():
        package.insert(0, folder.name)
        folder = folder.parent
    if not package:  # a __main__.py outside a package: run as a script
        return list(sys.argv)
    return ["python", "-m", ".".join(package), *sys.argv[1:]]


def checkout_state() -> dict[str, Any]:
    """The checkout's ``commit`` and whether tracked files differ from it (``dirty``), both
    None outside a git checkout."""
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {"commit": _git("rev-parse", "HEAD"), "dirty": None if status is None else bool(status)}


#: the checkout when this process imported its code: what a long run's results come from,
#: even when the checkout moves on while it runs
CHECKOUT_AT_IMPORT = checkout_state()


def provenance(command: list[str] | None = None) -> dict[str, Any]:
    """The record a result file carries.

    :param command: the command that produced the result (default: this process's
        :func:`this_command`)
    :return: ``commit`` and ``dirty`` of the checkout when this process imported its code
        (:data:`CHECKOUT_AT_IMPORT`; None outside a git checkout), ``commit_at_write``
        where the checkout has moved to another commit since, ``command``, ``packages``
        and ``date`` (UTC, ISO 8601)
    """
    record: dict[str, Any] = dict(CHECKOUT_AT_IMPORT)
    now = _git("rev-parse", "HEAD")
    if now != record["commit"]:
        record["commit_at_write"] = now
    return {
        **record,
        "command": " ".join(this_command() if command is None else command),
        "packages": package_versions(),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
