"""The result files' two rules: every file in ``benchmarks/results/`` is cited by the
README or the docs (git history keeps the rest), and every file says where it comes
from (commit, command, package versions, date).

A file says so in one of three ways: a JSON object's ``provenance`` key (what the
benchmark scripts write, :func:`sb3_ptp.common.provenance.provenance`), the
``provenance.json`` of the experiment runner's run folder it lies in (one record per
session that trained the run), or, for files made before results recorded provenance,
an entry of :data:`LEGACY`, reconstructed from git: the commit that added the file, its
date, and the command the docs gave for it (or the script with the arguments the file's
own ``settings`` record); their package versions were not recorded and say so. A legacy
file renamed since keeps its record under its new name, the old one in ``renamed_from``
(the name its recorded command wrote).

    .venv/bin/python benchmarks/results_provenance.py check      # what breaks a rule
    .venv/bin/python benchmarks/results_provenance.py prune      # git rm the uncited files
    .venv/bin/python benchmarks/results_provenance.py backfill --docs-at cebd2bf
"""

from __future__ import annotations

import argparse
import fnmatch
import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
#: reconstructed provenance of the files made before results recorded it
LEGACY = RESULTS / "legacy_provenance.json"
#: what a legacy record says of the package versions
NOT_RECORDED = "not recorded: made before result files recorded provenance"
#: the script that writes each family of result files, by the start of their names
SCRIPTS = {
    "planner_comparison": "planner_comparison.py",
    "pointmass": "pointmass_learning.py",
    "ptp": "ptp_learning.py",
    "sawyer": "sawyer_learning.py",
    "tdm_throughput": "tdm_throughput.py",
    "env_throughput": "env_throughput.py",
    "planning_latency": "planning_latency.py",
    "mpc_latency": "mpc_latency.py",
    "latent_costs": "latent_costs.py",
    "latent_linearity": "latent_linearity.py",
    "latent_step_counts": "latent_step_counts.py",
    "image_aliasing": "image_aliasing.py",
    "vae_projection": "vae_projection.py",
    "vae_dynamics_weight": "vae_dynamics_weight.py",
    "runner_scaling": "runner_scaling.py",
    "pointmaze_planning": "pointmaze_planning.py",
}


def _git(*args: str) -> str:
    done = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True)
    return done.stdout


def doc_texts(at: str | None = None) -> dict[str, str]:
    """The README and every doc, as in the work tree or at commit ``at``."""
    if at is None:
        paths = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
        return {str(path.relative_to(ROOT)): path.read_text() for path in paths}
    names = ["README.md"] + [
        name for name in _git("ls-tree", "--name-only", at, "docs/").split() if name.endswith(".md")
    ]
    return {name: _git("show", f"{at}:{name}") for name in names}


def result_files() -> list[Path]:
    """Every file under ``benchmarks/results/`` but :data:`LEGACY`."""
    return sorted(path for path in RESULTS.rglob("*") if path.is_file() and path != LEGACY)


def run_folder(path: Path) -> Path | None:
    """The experiment runner's run folder ``path`` lies in (one with a fingerprint)."""
    for folder in path.parents:
        if folder == RESULTS:
            return None
        if (folder / "fingerprint.json").exists():
            return folder
    return None


def expand_braces(pattern: str) -> list[str]:
    """The names a shell's brace pattern stands for: ``a_{x,y}.json`` -> ``a_x.json``,
    ``a_y.json`` (the docs write families of files so)."""
    match = re.search(r"\{([^{}]*)\}", pattern)
    if match is None:
        return [pattern]
    head, tail = pattern[: match.start()], pattern[match.end() :]
    return [
        name for part in match.group(1).split(",") for name in expand_braces(head + part + tail)
    ]


#: a word of the docs that names result files: a path under ``benchmarks/results/``, a
#: runner folder, or a file name with a result file's suffix (globs and braces allowed)
CITATION = re.compile(
    r"benchmarks/results/[\w.*{},/-]+"
    r"|[\w.*{},/-]*?(?:runs_[\w.*{},/-]*|[\w*{},-]+\.(?:json|csv|log|md|pt))"
)


def citations(texts: dict[str, str]) -> set[str]:
    """Every name or pattern of result files the docs give, relative to the results."""
    found = set()
    for text in texts.values():
        for word in CITATION.findall(text):
            word = word.split("benchmarks/results/", 1)[-1].strip("/")
            found.update(expand_braces(word))
    return found


def is_cited(path: Path, patterns: set[str]) -> bool:
    """Whether a citation names ``path``, a folder above it, or a glob matching either,
    relative to the results (so a bare file name cites only a file directly in
    ``benchmarks/results/``: the run folders' ``state.json`` and the like need their
    folder named)."""
    relative = str(path.relative_to(RESULTS))
    folders = [str(f.relative_to(RESULTS)) for f in path.parents if RESULTS in f.parents]
    for pattern in patterns:
        if any(fnmatch.fnmatch(name, pattern) for name in [relative, *folders]):
            return True
    return False


def legacy_records() -> dict[str, Any]:
    return json.loads(LEGACY.read_text()) if LEGACY.exists() else {}


def blob(path: Path) -> str:
    """Git's object id of ``path``'s content (``git hash-object``), computed here."""
    content = path.read_bytes()
    return hashlib.sha1(b"blob %d\0" % len(content) + content).hexdigest()


def has_provenance(path: Path, legacy: dict[str, Any]) -> bool:
    """Whether ``path`` says where it comes from (a folder's README describes, and is
    exempt): a legacy record of this very content, its run's records, or a JSON
    object's ``provenance`` naming a commit."""
    record = legacy.get(str(path.relative_to(RESULTS)))
    if path.name == "README.md" or (record is not None and record.get("blob") == blob(path)):
        return True
    folder = run_folder(path)
    if folder is not None and (folder / "provenance.json").exists():
        return True
    if path.suffix != ".json":
        return False
    data = json.loads(path.read_text())
    record = data.get("provenance") if isinstance(data, dict) else None
    return isinstance(record, dict) and "commit" in record


def broken_rules() -> tuple[list[Path], list[Path]]:
    """The result files no doc cites, and those that do not say where they come from."""
    patterns, legacy = citations(doc_texts()), legacy_records()
    files = result_files()
    uncited = [path for path in files if not is_cited(path, patterns)]
    unknown = [path for path in files if not has_provenance(path, legacy)]
    return uncited, unknown


def commands_in(texts: dict[str, str]) -> list[tuple[str, str]]:
    """The lines of the docs' code blocks (continuation lines joined), each with its
    command (the line without a trailing comment, which may name the file it writes)."""
    commands = []
    for text in texts.values():
        for block in re.findall(r"```[a-z]*\n(.*?)```", text, re.S):
            for line in re.sub(r"\\\n\s*", " ", block).splitlines():
                command = line.split("  #", 1)[0].strip()
                if command and not command.startswith("#"):
                    commands.append((line, command))
    return commands


def added_in(path: Path) -> tuple[str | None, str | None]:
    """The commit that first added ``path`` and its date (None, None: never committed)."""
    relative = str(path.relative_to(ROOT))
    added = _git("log", "--diff-filter=A", "--format=%H %aI", "--", relative).split()
    return (added[-2], added[-1]) if added else (None, None)


def reconstructed(path: Path, commands: list[tuple[str, str]], docs_at: str) -> dict[str, Any]:
    """A legacy file's provenance, from git and the docs' commands (see the module)."""
    relative = str(path.relative_to(ROOT))
    commit, date = added_in(path)
    named = [command for line, command in commands if relative in line or f"/{path.name}" in line]
    record: dict[str, Any] = {
        "commit": commit,
        "date": date,
        "packages": NOT_RECORDED,
        "blob": blob(path),
    }
    grid = path.relative_to(RESULTS).parts
    if named:
        record["command"] = named[0]
    elif grid[0].startswith("runs_") and len(grid) > 2:  # a grid's shared part (its VAE)
        record["command"] = f"python -m sb3_ptp.experiments run {grid[1]}"
    else:
        settings = None
        if path.suffix == ".json":
            data = json.loads(path.read_text())
            settings = data.get("settings") if isinstance(data, dict) else None
        script = next((s for prefix, s in SCRIPTS.items() if path.name.startswith(prefix)), None)
        if settings is not None and script is not None:
            record["command"] = f"benchmarks/{script}"
            record["arguments"] = settings
        else:
            record["command"] = None
    record["reconstructed"] = (
        f"from git history (the commit that added the file) and, for the command, the docs "
        f"of commit {docs_at} and of today, or the file's own settings"
    )
    return record


def run_record(folder: Path, docs_at: str) -> dict[str, Any]:
    """A legacy run folder's provenance (the runner's format): the commit that added its
    state, and the runner's command for its experiment (from its fingerprint)."""
    commit, date = added_in(folder / "state.json")
    experiment = json.loads((folder / "fingerprint.json").read_text())["experiment"]
    return {
        "commit": commit,
        "date": date,
        "command": f"python -m sb3_ptp.experiments run {experiment}",
        "packages": NOT_RECORDED,
        "from_env_steps": None,
        "reconstructed": f"from git history (the commit that added the run's state.json; "
        f"docs of {docs_at}); the --root it ran under and any resumptions were not recorded",
    }


def backfill(docs_at: str) -> int:
    """Write a reconstructed record for every file without provenance: a run folder's
    ``provenance.json``, or an entry of :data:`LEGACY`. Returns how many were written."""
    commands = commands_in(doc_texts(docs_at)) + commands_in(doc_texts())
    legacy, written = legacy_records(), 0
    for path in result_files():
        if has_provenance(path, legacy):
            continue
        folder = run_folder(path)
        if folder is not None:
            write_json(folder / "provenance.json", [run_record(folder, docs_at)])
        else:
            legacy[str(path.relative_to(RESULTS))] = reconstructed(path, commands, docs_at)
        written += 1
    LEGACY.write_text(json.dumps(dict(sorted(legacy.items())), indent=1) + "\n")
    return written


def write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, indent=2) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("check", help="list the files that break a rule (exit 1 if any)")
    commands.add_parser("prune", help="git rm every result file no doc cites")
    fill = commands.add_parser("backfill", help="reconstruct the legacy files' provenance")
    fill.add_argument("--docs-at", required=True, help="the commit whose docs give commands")
    args = parser.parse_args()
    if args.command == "backfill":
        print(f"reconstructed the provenance of {backfill(args.docs_at)} files")
        return
    uncited, unknown = broken_rules()
    if args.command == "prune":
        if uncited:
            _git("rm", "-q", "--", *[str(path.relative_to(ROOT)) for path in uncited])
        print(f"removed {len(uncited)} uncited result files")
        return
    for path in uncited:
        print(f"not cited by any doc: {path.relative_to(ROOT)}")
    for path in unknown:
        print(f"no provenance: {path.relative_to(ROOT)}")
    sys.exit(1 if uncited or unknown else 0)


if __name__ == "__main__":
    main()
