"""A run's directory: its fingerprint, its evaluation CSV, its checkpoints and the state
that says which checkpoint is the last complete one (the only thing a resume trusts)."""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_ptp.common.provenance import provenance
from sb3_ptp.experiments.config import ConfigError, RunSpec
from sb3_ptp.experiments.metrics import METRICS
from sb3_ptp.experiments.registry import METHODS

#: The columns of ``evaluations.csv``.
CSV_COLUMNS = ("env_steps", "evaluation", "n_episodes", *METRICS, "train_wall_s", "eval_wall_s")


@dataclass(frozen=True)
class RunState:
    """The last complete checkpoint: its env steps and the training seconds up to it."""

    env_steps: int
    train_wall_s: float


def write_json(path: Path, data: dict[str, Any] | list[Any]) -> None:
    """Write atomically (a killed process leaves the old file or the new one)."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True))
    os.replace(tmp, path)


class RunDirectory:
    """``<root>/<experiment>/<learner>/<env>/seed<k>/`` of one run:

    - ``fingerprint.json``: the config it runs with (:meth:`RunSpec.fingerprint`)
    - ``evaluations.csv``: one row per evaluation and checkpoint (:data:`CSV_COLUMNS`)
    - ``checkpoints/<env steps>/``: the model at each evaluation point (and ``state.json``)
    - ``replay_buffer_<env steps>.*``: the buffer of the last checkpoint only
    - ``latent_states_<env steps>.npz``: image runs with the true-state reward, the true
      states of that buffer's latents (the last checkpoint's only)
    - ``state.json``: the last complete checkpoint, written last
    - ``provenance.json``: one record per session that trained the run (commit, command,
      package versions, date and the env steps it went on from)
    - ``tensorboard/``: SB3's training logs and the evaluations

    :param spec: the run
    """

    def __init__(self, spec: RunSpec) -> None:
        self.spec = spec
        self.path = spec.run_dir
        self.method = METHODS[spec.method]
        self.csv_path = self.path / "evaluations.csv"
        self.state_path = self.path / "state.json"
        self.fingerprint_path = self.path / "fingerprint.json"
        self.provenance_path = self.path / "provenance.json"
        self.tensorboard_dir = self.path / "tensorboard"

    # ---------------------------------------------------------------------- reading
    def state(self) -> RunState | None:
        """The last complete checkpoint, None before the first."""
        if not self.state_path.exists():
            return None
        data = json.loads(self.state_path.read_text())
        return RunState(int(data["env_steps"]), float(data["train_wall_s"]))

    def finished(self, state: RunState | None) -> bool:
        """Whether ``state`` (:meth:`state`) is at the budget: then the run's CSV, state and
        fingerprint are all it needs (the checkpoints may be gone, e.g. results kept
        without their models)."""
        return state is not None and state.env_steps >= self.spec.eval_steps[-1]

    def check_fingerprint(self) -> None:
        """Check that the directory holds this run, or none yet.

        :raises ConfigError: if the directory holds a run of another experiment or config,
            or an unfinished run whose last checkpoint (model, replay buffer or an image
            run's latent states) is missing
        """
        if not self.fingerprint_path.exists():
            return
        found = json.loads(self.fingerprint_path.read_text())
        wanted = json.loads(json.dumps(self.spec.fingerprint()))  # tuples as lists
        if found != wanted:
            differ = sorted(
                key for key in found.keys() | wanted.keys() if found.get(key) != wanted.get(key)
            )
            theirs = {key: found.get(key) for key in differ}
            ours = {key: wanted.get(key) for key in differ}
            raise ConfigError(
                f"{self.path} holds a run of another config (differs in {differ}: found "
                f"{theirs}, this grid has {ours}); use another --root or remove it"
            )
        state = self.state()
        if state is not None and state.env_steps not in self.spec.eval_steps:
            raise ConfigError(
                f"{self.path}: its last checkpoint is at {state.env_steps} env steps, not one of "
                f"this grid's eval_steps {list(self.spec.eval_steps)}"
            )
        if state is not None and not self.finished(state):
            needed = [self.model_path(state.env_steps), self.buffer_path(state.env_steps)]
            if self.spec.vae is not None and self.spec.vae["reward"] == "state":
                needed.append(self.latent_states_path(state.env_steps))  # its reward needs them
            missing = [str(path) for path in needed if not path.exists()]
            if missing:
                raise ConfigError(
                    f"{self.path}: state.json names the checkpoint at {state.env_steps} env "
                    f"steps, but {missing} is missing; restore it, or remove the run's "
                    "directory to start the run over"
                )

    def rows(self) -> list[dict[str, str]]:
        """The CSV's rows (as text)."""
        if not self.csv_path.exists():
            return []
        with self.csv_path.open(newline="") as file:
            return list(csv.DictReader(file))

    def model_path(self, env_steps: int) -> Path:
        return self.checkpoint_dir(env_steps) / self.method.model_file

    def checkpoint_dir(self, env_steps: int) -> Path:
        return self.path / "checkpoints" / str(env_steps)

    def buffer_path(self, env_steps: int) -> Path:
        return self.path / f"replay_buffer_{env_steps}{self.method.buffer_suffix}"

    def latent_states_path(self, env_steps: int) -> Path:
        """Image runs: the true states of the buffer's latents (``save_buffer_states``)."""
        return self.path / f"latent_states_{env_steps}.npz"

    # ---------------------------------------------------------------------- writing
    def start(self) -> RunState | None:
        """Check or write the fingerprint, drop what a kill left after the last complete
        checkpoint (CSV rows, a newer buffer) and return that checkpoint."""
        self.check_fingerprint()
        self.path.mkdir(parents=True, exist_ok=True)
        write_json(self.fingerprint_path, self.spec.fingerprint())
        state = self.state()
        done = state.env_steps if state else 0
        rows = self.rows()
        kept = [row for row in rows if int(row["env_steps"]) <= done]
        if len(kept) != len(rows) or not self.csv_path.exists():
            self._write_rows(kept)
        self._remove_buffers(keep=done)
        if not self.finished(state):
            self._record_session(done)
        return state

    def _record_session(self, from_env_steps: int) -> None:
        """Add this session's provenance, so a run resumed under another commit says so."""
        records = (
            json.loads(self.provenance_path.read_text()) if self.provenance_path.exists() else []
        )
        records.append({**provenance(), "from_env_steps": from_env_steps})
        write_json(self.provenance_path, records)

    def commit(self, model: Any, rows: list[dict[str, Any]], train_wall_s: float) -> Path:
        """Save a checkpoint at ``model.num_timesteps``: model, buffer, CSV rows and, last,
        the state naming it; then remove the older buffer. Returns the checkpoint's folder."""
        steps = int(model.num_timesteps)
        folder = self.checkpoint_dir(steps)
        folder.mkdir(parents=True, exist_ok=True)
        model.save(self.model_path(steps))
        model.save_replay_buffer(self.buffer_path(steps))
        with self.csv_path.open("a", newline="") as file:
            csv.DictWriter(file, CSV_COLUMNS).writerows(rows)
        state = {"env_steps": steps, "train_wall_s": round(train_wall_s, 2)}
        write_json(folder / "state.json", state)
        write_json(self.state_path, state)
        self._remove_buffers(keep=steps)
        return folder

    def _write_rows(self, rows: list[dict[str, Any]]) -> None:
        tmp = self.csv_path.with_suffix(".tmp")
        with tmp.open("w", newline="") as file:
            writer = csv.DictWriter(file, CSV_COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, self.csv_path)

    def _remove_buffers(self, keep: int) -> None:
        for path in self.path.glob(f"replay_buffer_*{self.method.buffer_suffix}"):
            if path != self.buffer_path(keep):
                path.unlink()
        for path in self.path.glob("latent_states_*.npz"):
            if path != self.latent_states_path(keep):
                path.unlink()
