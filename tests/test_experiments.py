"""The experiment runner: the smoke grid locally and on a local Ray, a killed run resumed
from its checkpoint, the image grid with its VAE trained once and checked on resume, plots
from CSVs, the metrics, and bad input refused before any run."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections import namedtuple
from collections.abc import Callable
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np
import pytest
import ray
import yaml
from ray import tune
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.save_util import load_from_pkl

import sb3_ptp.experiments.checkpoints
import sb3_ptp.experiments.latent
from gym_ptp import geometry
from sb3_ptp import TDM
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.experiments import (
    ConfigError,
    experiment_tables,
    load_experiment,
    plot_experiment,
    run_experiment,
    run_one,
    summarize,
)
from sb3_ptp.experiments.checks import check_grid, probe
from sb3_ptp.experiments.config import CONFIG_DIR
from sb3_ptp.experiments.latent import EpisodeTrueStates, weights_sha256
from sb3_ptp.experiments.metrics import ORACLE_MAX_STEPS, pointmass_oracle_steps
from sb3_ptp.experiments.plots import read_curves, seed_band
from sb3_ptp.experiments.registry import EVALUATIONS
from sb3_ptp.experiments.runner import load_checkpoint
from sb3_ptp.vae import ConvVAE, VAEConfig
from sb3_ptp.vae.wrapper import VecLatentGoalWrapper

FIXTURES = Path(__file__).parent / "fixtures" / "experiments"
ENV_DIR = "ptp_PointmassUWall-v0"
SMOKE = yaml.safe_load((CONFIG_DIR / "experiments" / "smoke.yml").read_text())
IMAGE_DIR = "ptp_PointmassUWall-Image-v0"
SMOKE_IMAGE = yaml.safe_load((CONFIG_DIR / "experiments" / "smoke_image.yml").read_text())
TINY_VAE = SMOKE_IMAGE["vae"]


def experiment_file(tmp_path: Path, name: str, **changes: Any) -> Path:
    """The smoke experiment with top-level ``changes``, as ``<tmp_path>/<name>.yml``."""
    path = tmp_path / f"{name}.yml"
    path.write_text(yaml.safe_dump({**SMOKE, **changes}))
    return path


def rows(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "evaluations.csv").open(newline="") as file:
        return list(csv.DictReader(file))


def evaluated(run_dir: Path) -> list[tuple[int, str]]:
    """(env steps, evaluation) of each CSV row, in the CSV's order."""
    return [(int(row["env_steps"]), row["evaluation"]) for row in rows(run_dir)]


def buffer_names(run_dir: Path) -> list[str]:
    """The replay buffer files in the run's directory, sorted."""
    return sorted(path.name for path in run_dir.glob("replay_buffer_*"))


def assert_complete_grid(root: Path, name: str = "smoke") -> None:
    """Every run of the smoke grid wrote each evaluation once at each evaluation point,
    a checkpoint at each point and only its latest replay buffer."""
    for learner, settings in SMOKE["learners"].items():
        run_dir = root / name / learner / ENV_DIR / "seed0"
        wanted = [(s, e) for s in SMOKE["eval_steps"] for e in settings["evaluations"]]
        assert evaluated(run_dir) == wanted
        for row in rows(run_dir):  # each row sums up SMOKE["episodes"] whole episodes
            n = int(row["n_episodes"])
            final, reached = float(row["success_final"]) * n, float(row["success_any"]) * n
            assert n == SMOKE["episodes"] and final.is_integer() and reached.is_integer()
            assert final <= reached  # an episode that ends at its goal got there
            assert (row["steps_to_success"] == "") == (reached == 0)
            assert 0 <= float(row["final_distance"]) < np.inf
        for steps in SMOKE["eval_steps"]:
            assert any((run_dir / "checkpoints" / str(steps)).glob("model.*"))
        assert buffer_names(run_dir) == [
            f"replay_buffer_300.{'npz' if learner == 'mpc' else 'pkl'}"
        ]
        assert list((run_dir / "tensorboard").rglob("events.out.tfevents.*"))


def test_smoke_grid_runs_locally_and_plots(tmp_path: Path) -> None:
    results = run_experiment("smoke", root=tmp_path, workers=3)
    assert [(r.name, r.resumed_from, r.env_steps) for r in results] == [
        (f"{learner}/ptp/PointmassUWall-v0/seed0", 0, 300) for learner in sorted(SMOKE["learners"])
    ]
    assert_complete_grid(tmp_path)
    (logged,) = [json.loads(line) for line in (tmp_path / "smoke" / "grid_log.jsonl").open()]
    assert {k: logged[k] for k in ("backend", "workers", "runs", "trained", "failed")} == {
        "backend": "local",
        "workers": 3,
        "runs": 3,
        "trained": 3,
        "failed": 0,
    }
    assert 0 < logged["wall_s"] < 600
    # The disk check's estimates against the files the runs wrote (the smoke buffers hold
    # all of their 300 transitions of 1000, the models are zipped or torch files).
    for spec in load_experiment("smoke").runs(tmp_path):
        buffer, model = probe(spec)
        (buffer_file,) = spec.run_dir.glob("replay_buffer_*")
        (model_file,) = (spec.run_dir / "checkpoints" / "300").glob("model.*")
        assert 0.5 < buffer_file.stat().st_size / buffer < 1.5, (spec.name, buffer)
        assert 0.5 < model_file.stat().st_size / model < 1.5, (spec.name, model)
    # A finished run resumes at its end: it trains and evaluates nothing more.
    spec = load_experiment("smoke").runs(tmp_path, learners=["tdm"])[0]
    before = rows(spec.run_dir)
    assert run_one(spec).resumed_from == 300
    assert rows(spec.run_dir) == before
    written = plot_experiment("smoke", tmp_path)
    assert {p.name for p in written} == {
        f"{ENV_DIR}_success_final.png",
        f"{ENV_DIR}_final_distance.png",
        f"{ENV_DIR}_planned_episode.gif",
    }
    assert all(p.stat().st_size > 10_000 for p in written if p.suffix == ".png")
    frames = iio.imread(tmp_path / "smoke" / "plots" / f"{ENV_DIR}_planned_episode.gif", index=None)
    assert frames.shape[1:] == (240, 240, 3) and len(frames) > 1  # equal frames are merged
    # Its results alone (CSV, state and fingerprint, as a results folder keeps them) still
    # make a finished run; an unfinished one whose checkpoint is gone fails before running.
    shutil.rmtree(spec.run_dir / "checkpoints")
    for path in spec.run_dir.glob("replay_buffer_*"):
        path.unlink()
    results = run_experiment("smoke", root=tmp_path, learners=["tdm"])
    assert [(r.resumed_from, r.env_steps) for r in results] == [(300, 300)]
    assert rows(spec.run_dir) == before
    (spec.run_dir / "state.json").write_text(json.dumps({"env_steps": 150, "train_wall_s": 1.0}))
    with pytest.raises(ConfigError, match=r"checkpoint at 150 env steps, but .*model.zip"):
        run_experiment("smoke", root=tmp_path, learners=["tdm"])


def test_smoke_grid_on_a_local_ray(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture
) -> None:
    restored = []
    restore = tune.Tuner.restore

    def spied_restore(path: str, *args: Any, **kwargs: Any) -> Any:
        restored.append(Path(path))
        return restore(path, *args, **kwargs)

    monkeypatch.setattr(tune.Tuner, "restore", spied_restore)
    ray.init(num_cpus=3, include_dashboard=False)
    try:
        results = run_experiment("smoke", root=tmp_path, backend="ray", workers=3)
        assert_complete_grid(tmp_path)
        csvs = {path: path.read_text() for path in (tmp_path / "smoke").rglob("evaluations.csv")}
        # The same grid again: Tune restores its experiment, and nothing runs twice.
        again = run_experiment("smoke", root=tmp_path, backend="ray", workers=3)
    finally:
        ray.shutdown()
    assert sorted(r.env_steps for r in results) == [300, 300, 300]
    reported = list((tmp_path / "smoke" / "ray").rglob("checkpoint_*/state.json"))
    assert len(reported) == len(SMOKE["learners"])  # Tune keeps the latest of each trial
    assert [path.parent for path in restored] == [tmp_path.resolve() / "smoke" / "ray"]
    # restored, not relaunched: each run's own report, unchanged, resumed from its last
    # checkpoint as the local backend says it
    assert [(r.name, r.env_steps, r.wall_s) for r in again] == [
        (r.name, r.env_steps, r.wall_s) for r in results
    ]
    assert [r.resumed_from for r in results] == [0, 0, 0]
    assert [r.resumed_from for r in again] == [300, 300, 300]
    local = run_experiment("smoke", root=tmp_path, backend="local", workers=3)
    assert [(r.name, r.resumed_from) for r in local] == [(r.name, r.resumed_from) for r in again]
    assert {path: path.read_text() for path in csvs} == csvs
    assert "Trial status" not in capfd.readouterr().out  # Tune's tables only when asked


def test_the_local_backend_never_imports_ray(tmp_path: Path) -> None:
    """A stand-in ``ray`` package first on the path (the pool's spawned workers inherit
    it) records any import, caught or not, in the runner or in its runs."""
    shim, marker = tmp_path / "shim", tmp_path / "ray_imported"
    (shim / "ray").mkdir(parents=True)
    (shim / "ray" / "__init__.py").write_text(
        f"open({str(marker)!r}, 'a').close()\nraise ImportError('ray is not for local runs')\n"
    )
    script = (
        "from sb3_ptp.experiments import run_experiment\n"
        f"run_experiment('smoke', root={str(tmp_path / 'runs')!r}, workers=2)\n"
    )
    path = os.pathsep.join([str(shim), *filter(None, [os.environ.get("PYTHONPATH")])])
    env = {**os.environ, "PYTHONPATH": path}
    subprocess.run([sys.executable, "-c", script], check=True, timeout=600, env=env)
    assert not marker.exists(), "the local backend imported ray"
    assert_complete_grid(tmp_path / "runs")


def start_until_checkpoint(
    command: list[str], state: Path, ready: Callable[[], bool] = lambda: True
) -> subprocess.Popen:
    """Start the CLI ``command`` in a session of its own and return it once the run's
    ``state`` file names a checkpoint and ``ready()`` holds (or it ended, or 300 s)."""
    runner = subprocess.Popen(
        command, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 300
    while (
        not (state.exists() and ready()) and runner.poll() is None and time.monotonic() < deadline
    ):
        time.sleep(0.02)
    return runner


def kill_after_first_checkpoint(
    command: list[str], state: Path, ready: Callable[[], bool] = lambda: True
) -> int:
    """Start the CLI ``command``, SIGKILL every process of its session (its pool's workers,
    or its local Ray, whose trial workers lead process groups of their own) once the run's
    ``state`` file names a checkpoint and ``ready()`` holds, and return the checkpoint's
    env steps once none of them is left to write another."""
    runner = start_until_checkpoint(command, state, ready)
    while live := session_processes(runner.pid):
        for pid in live:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        time.sleep(0.02)
    runner.wait()
    return json.loads(state.read_text())["env_steps"]


def session_processes(session: int) -> list[int]:
    """The live (not zombie) processes of the session ``session``, read from ``/proc``."""
    live = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            in_session = os.getsid(int(entry.name)) == session
            zombie = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
        except (ProcessLookupError, FileNotFoundError, PermissionError):
            continue
        if in_session and not zombie:
            live.append(int(entry.name))
    return live


def test_a_killed_run_resumes_from_its_checkpoint(tmp_path: Path) -> None:
    budget = 1500
    tdm = {**SMOKE["learners"]["tdm"], "evaluations": ["mf_tdm_short"]}
    tdm["hyperparams"] = {**tdm["hyperparams"], "buffer_size": 2000}
    path = experiment_file(
        tmp_path,
        "killed",
        budget=budget,
        eval_steps=list(range(150, budget + 1, 150)),
        learners={"tdm": tdm},
    )
    spec = load_experiment(path).runs(tmp_path)[0]
    state = spec.run_dir / "state.json"
    command = [sys.executable, "-m", "sb3_ptp.experiments", "run", str(path)]
    killed_at = kill_after_first_checkpoint([*command, "--root", str(tmp_path)], state)
    assert 150 <= killed_at < budget
    before = [row for row in rows(spec.run_dir) if int(row["env_steps"]) <= killed_at]

    result = run_one(spec)
    assert (result.resumed_from, result.env_steps) == (killed_at, budget)
    after = rows(spec.run_dir)
    assert [int(row["env_steps"]) for row in after] == list(range(150, budget + 1, 150))
    assert after[: len(before)] == before  # the finished evaluations were not rerun
    assert (
        TDM.load(spec.run_dir / "checkpoints" / str(budget) / "model.zip").num_timesteps == budget
    )
    buffer = load_from_pkl(spec.run_dir / f"replay_buffer_{budget}.pkl")
    assert buffer.pos == budget and not buffer.full  # each step's transition once: none lost
    # one provenance record per session that trained it: the killed one and this one
    sessions = json.loads((spec.run_dir / "provenance.json").read_text())
    assert [record["from_env_steps"] for record in sessions] == [0, killed_at]
    assert "sb3_ptp.experiments run" in sessions[0]["command"]
    assert all(record["packages"]["torch"] and record["date"] for record in sessions)
    run_one(spec)  # a finished run trains nothing and records no session
    assert len(json.loads((spec.run_dir / "provenance.json").read_text())) == 2


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_the_workers_exit_when_the_runner_is_killed(tmp_path: Path, backend: str) -> None:
    """SIGTERM to the runner alone (not its session) leaves no worker training on: not a
    pool worker, nor a Ray trial worker or the local Ray the runner started."""
    tdm = {**SMOKE["learners"]["tdm"], "evaluations": ["mf_tdm_short"]}
    path = experiment_file(
        tmp_path, "orphans", budget=100_000, eval_steps=[150, 100_000], learners={"tdm": tdm}
    )
    state = load_experiment(path).runs(tmp_path)[0].run_dir / "state.json"
    command = [sys.executable, "-m", "sb3_ptp.experiments", "run", str(path)]
    command += ["--root", str(tmp_path), "--backend", backend, "--workers", "1"]
    runner = start_until_checkpoint(command, state)
    assert len(session_processes(runner.pid)) >= 2, "no worker was training"
    runner.terminate()
    runner.wait(timeout=60)
    deadline = time.monotonic() + 60
    while session_processes(runner.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert session_processes(runner.pid) == []


def test_a_killed_ray_grid_resumes_through_tune_restore(tmp_path: Path) -> None:
    """The CLI on its own local Ray (``--backend ray`` without ``--address``), killed with
    its process group once a run has checkpointed; the same command again restores the
    Tune experiment, and each run goes on from its last checkpoint."""
    budget = 450
    tdm = {**SMOKE["learners"]["tdm"], "evaluations": ["mf_tdm_short"]}
    tdm["hyperparams"] = {**tdm["hyperparams"], "buffer_size": 1000}
    eval_steps = list(range(150, budget + 1, 150))
    path = experiment_file(
        tmp_path, "killed_ray", budget=budget, eval_steps=eval_steps, learners={"tdm": tdm}
    )
    spec = load_experiment(path).runs(tmp_path)[0]
    state = spec.run_dir / "state.json"
    command = [sys.executable, "-m", "sb3_ptp.experiments", "run", str(path)]
    command += ["--root", str(tmp_path), "--backend", "ray", "--workers", "1"]
    # Killed once Tune has saved its experiment state too: before that, there is no Tune
    # experiment to restore, and a rerun rightly starts a new one.
    tune_dirs = tmp_path / "killed_ray" / "ray"

    def saved() -> bool:
        return any(tune.Tuner.can_restore(str(path)) for path in tune_dirs.glob("tune_*"))

    killed_at = kill_after_first_checkpoint(command, state, saved)
    assert 150 <= killed_at < budget
    before = [row for row in rows(spec.run_dir) if int(row["env_steps"]) <= killed_at]

    again = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert f"{spec.name}: {budget} env steps (from {killed_at})" in again.stdout
    # Restored: a new Tuner would have added a trial of another id (its folder's suffix).
    assert len(list((tmp_path / "killed_ray" / "ray").glob("tune_*/tdm_*"))) == 1
    after = rows(spec.run_dir)
    assert [int(row["env_steps"]) for row in after] == eval_steps
    assert after[: len(before)] == before  # the finished evaluations were not rerun
    buffer = load_from_pkl(spec.run_dir / f"replay_buffer_{budget}.pkl")
    assert buffer.pos == budget and not buffer.full  # each step's transition once


class Killed(Exception):
    """Stands for a kill inside a commit."""


def test_a_run_killed_inside_a_commit_resumes_from_the_checkpoint_before(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Killed after the 300-step commit wrote its model, buffer and CSV rows but before
    its state.json named it complete: the resume drops those rows and that buffer and
    trains from the 150-step checkpoint again."""
    spec = load_experiment("smoke").runs(tmp_path, learners=["tdm"])[0]
    write_json = sb3_ptp.experiments.checkpoints.write_json

    def killed_before_naming_300(path: Path, data: dict[str, Any]) -> None:
        if path == spec.run_dir / "state.json" and data["env_steps"] == 300:
            raise Killed
        write_json(path, data)

    monkeypatch.setattr(sb3_ptp.experiments.checkpoints, "write_json", killed_before_naming_300)
    with pytest.raises(Killed):
        run_one(spec)
    monkeypatch.undo()
    evaluations = SMOKE["learners"]["tdm"]["evaluations"]
    left = evaluated(spec.run_dir)
    assert left == [(steps, name) for steps in (150, 300) for name in evaluations]
    assert buffer_names(spec.run_dir) == ["replay_buffer_150.pkl", "replay_buffer_300.pkl"]
    before = rows(spec.run_dir)[: len(evaluations)]

    # Starting the run again drops what the kill left after the last complete checkpoint.
    state = sb3_ptp.experiments.checkpoints.RunDirectory(spec).start()
    assert state is not None and state.env_steps == 150
    assert rows(spec.run_dir) == before
    assert buffer_names(spec.run_dir) == ["replay_buffer_150.pkl"]

    result = run_one(spec)
    assert (result.resumed_from, result.env_steps) == (150, 300)
    assert evaluated(spec.run_dir) == left  # each once
    assert rows(spec.run_dir)[: len(evaluations)] == before
    assert buffer_names(spec.run_dir) == ["replay_buffer_300.pkl"]
    assert load_from_pkl(spec.run_dir / "replay_buffer_300.pkl").pos == 300


def test_image_grid_trains_its_vae_once_resumes_and_refuses_another_vae(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def image_grid(folder: str, **changes: Any) -> Path:
        """``smoke_image`` with top-level ``changes``, under the same experiment name."""
        path = tmp_path / folder / "smoke_image.yml"
        path.parent.mkdir()
        path.write_text(yaml.safe_dump({**SMOKE_IMAGE, **changes}))
        return path

    half = run_experiment(image_grid("half", budget=150, eval_steps=[150]), root=tmp_path)
    assert [(r.resumed_from, r.env_steps) for r in half] == [(0, 150), (0, 150)]
    vae_dir = tmp_path / "smoke_image" / "vae"
    assert json.loads((vae_dir / "source.json").read_text())["train"]["samples"] == 200

    # Extended to the full budget, the runs resume mid-way with the saved VAE (training
    # another would fail here) and the true states of their buffers' latents.
    def no_training(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("the VAE was trained again")

    monkeypatch.setattr(sb3_ptp.experiments.latent, "train_vae", no_training)
    results = run_experiment("smoke_image", root=tmp_path, workers=2)
    assert [(r.name, r.resumed_from, r.env_steps) for r in results] == [
        (f"{learner}/ptp/PointmassUWall-Image-v0/seed0", 150, 300)
        for learner in sorted(SMOKE_IMAGE["learners"])
    ]
    csvs = {}
    for learner, settings in SMOKE_IMAGE["learners"].items():
        run_dir = tmp_path / "smoke_image" / learner / IMAGE_DIR / "seed0"
        wanted = [(s, e) for s in SMOKE_IMAGE["eval_steps"] for e in settings["evaluations"]]
        assert evaluated(run_dir) == wanted
        assert all(float(row["final_distance"]) > 0 for row in rows(run_dir))  # true states
        assert [p.name for p in run_dir.glob("latent_states_*")] == ["latent_states_300.npz"]
        fingerprint = json.loads((run_dir / "fingerprint.json").read_text())
        assert fingerprint["vae"]["reward"] == "state"
        csvs[run_dir] = rows(run_dir)
    vae = ConvVAE.load(vae_dir / "vae")
    assert fingerprint["vae"]["weights_sha256"] == weights_sha256(vae)
    assert fingerprint["vae"]["config"]["dynamics_weight"] == 1.0
    written = plot_experiment("smoke_image", tmp_path)
    assert f"{IMAGE_DIR}_planned_episode.gif" in {p.name for p in written}
    # A loaded checkpoint trains on: its env knows the true states of the buffer's latents,
    # which the true-state reward of relabelled goals needs.
    checkpoint = load_checkpoint(run_dir)
    assert checkpoint is not None and checkpoint.model.num_timesteps == 300
    checkpoint.model.learn(50, reset_num_timesteps=False)
    assert checkpoint.model.num_timesteps == 350

    # Another VAE is refused before any run: another spec, another saved VAE, and (with
    # the experiment's VAE folder gone) runs fingerprinted with another VAE.
    other = ConvVAE(VAEConfig(action_dim=2, dynamics_weight=1.0))
    other.save(tmp_path / "other_vae")
    refusals = [
        ({**TINY_VAE, "epochs": 2}, r"holds a VAE from .* trains one with"),
        ({"path": str(tmp_path / "other_vae")}, r"holds another VAE"),
    ]
    for index, (vae_section, message) in enumerate(refusals):
        path = image_grid(f"changed{index}", vae=vae_section)
        with pytest.raises(ConfigError, match=message):
            run_experiment(path, root=tmp_path)
    # With the experiment's VAE folder gone, neither a saved VAE nor the training spec's
    # (not trained again: ``train_vae`` fails here) is put there before the grid's checks.
    shutil.rmtree(vae_dir)
    for grid in (path, image_grid("unchanged")):
        with pytest.raises(
            ConfigError, match=r"holds a run of another config \(differs in \['vae'\]"
        ):
            run_experiment(grid, root=tmp_path)
        assert not vae_dir.exists()
    assert {run_dir: rows(run_dir) for run_dir in csvs} == csvs


def test_image_run_with_the_latent_reward_resumes_without_true_states(tmp_path: Path) -> None:
    """The latent reward (Eq. 4) needs no true states, so its checkpoints save none, and a
    run resumes from them all the same."""
    grid = {
        **SMOKE_IMAGE,
        "vae": {**TINY_VAE, "reward": "latent"},
        "learners": {"tdm": {**SMOKE_IMAGE["learners"]["tdm"], "evaluations": ["ptp"]}},
    }
    path = tmp_path / "smoke_image.yml"
    path.write_text(yaml.safe_dump({**grid, "budget": 150, "eval_steps": [150]}))
    run_experiment(path, root=tmp_path)
    path.write_text(yaml.safe_dump(grid))
    [result] = run_experiment(path, root=tmp_path)
    assert (result.resumed_from, result.env_steps) == (150, 300)
    run_dir = tmp_path / "smoke_image" / "tdm" / IMAGE_DIR / "seed0"
    assert evaluated(run_dir) == [(150, "ptp"), (300, "ptp")]
    assert list(run_dir.glob("latent_states_*")) == []
    assert json.loads((run_dir / "fingerprint.json").read_text())["vae"]["reward"] == "latent"


def test_image_episodes_record_their_true_states_for_the_oracle() -> None:
    """The latents an image test episode starts from map back to the exact true states:
    those of the state test task with the same seed."""

    class Still:
        def predict(self, obs: Any, **kwargs: Any) -> tuple[np.ndarray, None]:
            return np.zeros((1, 2), np.float32), None

    state = evaluate_goal_policy(Still(), make_vec_env("ptp/PointmassUWall-Test-v0"), 3, seed=5)
    images = make_vec_env("ptp/PointmassUWall-Image-Test-v0")
    env = EpisodeTrueStates(VecLatentGoalWrapper(images, ConvVAE(VAEConfig())))
    latent = evaluate_goal_policy(Still(), env, 3, seed=5)
    assert latent["starts"][0].shape == (16,)
    np.testing.assert_array_equal(env.starts, state["starts"])
    np.testing.assert_array_equal(env.goals, state["goals"])


def test_plots_from_fixture_csvs(tmp_path: Path) -> None:
    written = plot_experiment("fixture_grid", FIXTURES, out=tmp_path, gif=False)
    assert sorted(p.name for p in written) == [
        f"{ENV_DIR}_final_distance.png",
        f"{ENV_DIR}_success_final.png",
    ]
    assert all(p.stat().st_size > 10_000 for p in written)  # not blank
    with pytest.raises(FileNotFoundError, match="no evaluations.csv"):
        plot_experiment("no_such_grid", FIXTURES, out=tmp_path)
    # The lines and bands drawn: mean and min-max over the two seeds of the CSVs.
    curves = read_curves(FIXTURES, "fixture_grid", "success_final")
    assert sorted(curves) == [
        (ENV_DIR, "mf_tdm_short"),
        (ENV_DIR, "planning_tdm_valid"),
        (ENV_DIR, "td3_her"),
    ]
    band = seed_band(curves[ENV_DIR, "planning_tdm_valid"])
    np.testing.assert_array_equal(band["steps"], [1000, 2000, 3000])
    np.testing.assert_allclose(band["mean"], [0.25, 0.55, 0.85])
    np.testing.assert_allclose(band["low"], [0.2, 0.5, 0.8])
    np.testing.assert_allclose(band["high"], [0.3, 0.6, 0.9])


def test_plots_of_results_kept_without_their_checkpoints(tmp_path: Path) -> None:
    """A finished run kept as its CSV, state and fingerprint (as in benchmarks/results/)
    gets its panels and no GIF: its last model is not there to plan with."""
    shutil.copytree(FIXTURES / "fixture_grid", tmp_path / "fixture_grid")
    spec = load_experiment("smoke").runs(tmp_path, learners=["tdm"])[0]
    run_dir = tmp_path / "fixture_grid" / "tdm" / ENV_DIR / "seed0"
    (run_dir / "fingerprint.json").write_text(json.dumps(spec.fingerprint()))
    (run_dir / "state.json").write_text(json.dumps({"env_steps": 3000, "train_wall_s": 30.0}))
    written = plot_experiment("fixture_grid", tmp_path)
    assert sorted(p.name for p in written) == [
        f"{ENV_DIR}_final_distance.png",
        f"{ENV_DIR}_success_final.png",
    ]


def test_tables_from_fixture_csvs() -> None:
    text = experiment_tables("fixture_grid", FIXTURES, ("success_final", "steps_to_success"))
    lines = text.splitlines()
    assert lines[0] == "ptp/PointmassUWall-v0"
    assert "| success_final | 1,000 | 2,000 | 3,000 |" in lines
    # the mean over seeds, then each seed's value in seed order
    assert (
        "| `planning_tdm_valid` (2 seeds) | 25% (20% / 30%) | 55% (50% / 60%) | 85% (80% / 90%) |"
        in lines
    )
    # a metric missing for a seed (no success: no steps) averages the seeds that have it
    assert (
        "| `mf_tdm_short` (2 seeds) | 60.00 | 60.00 (60.00 / 60.00) | 60.00 (60.00 / 60.00) |"
        in lines
    )
    with pytest.raises(FileNotFoundError, match="no evaluations"):
        experiment_tables("no_such_grid", FIXTURES, ("success_final",))


class ScriptedEpisodes:
    """Three pointmass episodes whose metrics are known in advance: the first follows the
    shortest-path oracle to its goal and stays there, the second follows it to its goal,
    then heads back to its start, the third stands still."""

    def __init__(self) -> None:
        self.episode, self.start, self.arrival, self.steps = -1, np.zeros(2), 0, 0

    def predict(
        self, obs: dict[str, np.ndarray], episode_start: np.ndarray, **kwargs: Any
    ) -> tuple[np.ndarray, None]:
        position, goal = obs["observation"][0], obs["desired_goal"][0]
        if episode_start[0]:
            self.episode, self.start, self.steps = self.episode + 1, position.copy(), 0
            self.arrival = pointmass_oracle_steps(position, goal)
        self.steps += 1
        if self.episode == 2:
            action = np.zeros(2, np.float32)
        elif self.episode == 1 and self.steps > self.arrival:
            action = geometry.oracle_action(position, self.start)
        else:
            action = geometry.oracle_action(position, goal)
        return action[None], None


def test_metrics_are_computed_once_from_the_episodes() -> None:
    env = make_vec_env("ptp/PointmassUWall-v0", n_envs=1)
    scores = evaluate_goal_policy(ScriptedEpisodes(), env, 3, seed=4, final_info_keys=("distance",))
    arrivals = [pointmass_oracle_steps(s, g) for s, g in zip(scores["starts"], scores["goals"])]
    assert min(arrivals) > 5  # every goal some way off its start: the script means something
    assert scores["first_success_steps"] == [arrivals[0], arrivals[1], None]
    metrics = summarize(scores, "distance", oracle_steps=pointmass_oracle_steps)
    assert metrics == {
        "success_final": pytest.approx(1 / 3),  # the first episode only
        "success_any": pytest.approx(2 / 3),  # the second got there too, then left
        "steps_to_success": pytest.approx((arrivals[0] + arrivals[1]) / 2),
        "steps_over_oracle": pytest.approx(1.0),  # both as fast as the oracle
        "final_distance": pytest.approx(np.mean(scores["distances"])),
    }
    distances = scores["distances"]
    start_to_goal = np.linalg.norm(scores["starts"][2] - scores["goals"][2])
    assert distances[0] < 1.0 <= distances[1] and distances[2] == pytest.approx(start_to_goal)
    # Where each episode ended: as far from its goal as the env measured, the third where
    # it started (it never moved).
    ends, goals = np.array(scores["ends"]), np.array(scores["goals"])
    np.testing.assert_allclose(np.linalg.norm(ends - goals, axis=1), distances, rtol=1e-5)
    np.testing.assert_array_equal(ends[2], scores["starts"][2])
    assert summarize(scores, "distance")["steps_over_oracle"] is None  # no oracle given


def test_the_oracle_counts_at_least_one_step_and_gives_up_on_a_goal_it_cannot_reach(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    start, goal = np.array([-3.0, -3.0]), np.array([3.0, 3.0])
    assert pointmass_oracle_steps(goal, goal) == 1  # already there: no ratio over zero
    assert 20 < pointmass_oracle_steps(start, goal) < ORACLE_MAX_STEPS
    monkeypatch.setattr(geometry, "oracle_action", lambda state, goal: np.zeros(2))
    with pytest.raises(ValueError, match=r"did not reach the goal .* in 1000 steps"):
        pointmass_oracle_steps(start, goal)


def tdm_with(**settings: Any) -> dict[str, Any]:
    return {"tdm": {**SMOKE["learners"]["tdm"], **settings}}


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"learners": tdm_with(method="dqn")}, r"unknown method \['dqn'\]"),
        ({"learners": tdm_with(evaluations=["mf_tdm_shrt"])}, r"unknown evaluation"),
        ({"learners": tdm_with(evaluations=["td3_her"])}, r"runs on \['td3_her'\] models"),
        ({"learners": tdm_with(hyperparams={"max_taux": 5})}, r"tdm does not take \['max_taux'\]"),
        ({"learners": tdm_with(hyperparams={"seed": 5})}, r"tdm does not take \['seed'\]"),
        ({"learners": {"../tdm": SMOKE["learners"]["tdm"]}}, r"a learner name is"),
        ({"envs": ["ptp/NoSuchEnv-v0"]}, r"unknown env \['ptp/NoSuchEnv-v0'\]"),
        ({"eval_steps": [150, 250]}, r"up to the budget \(300\)"),
        ({"seeds": [0, 0]}, r"seeds repeats"),
        ({"episodes": 0}, r"episodes must be an integer >= 1"),
        # The planner: section, checked by the planner's constructor when it is read.
        (
            {"planner": {"populaton_size": 3}},
            r"planner: unknown planner argument\(s\) \['populaton_size'\]",
        ),
        (
            {"planner": {**SMOKE["planner"], "objective": "value"}},
            r"planner: unknown planner argument\(s\) \['objective'\] for PaperCEM",
        ),
        (
            {"planner": {**SMOKE["planner"], "name": "papr"}},
            r"planner: planner must be one of \['cem', 'graph', 'paper'\], got 'papr'",
        ),
        (
            {"planner": {**SMOKE["planner"], "start": "gauss"}},
            r"planner: start must be one of \['graph', 'prior', 'seen'\], got 'gauss'",
        ),
        ({"planner": ["paper"]}, r"planner must be a mapping \{name: preset"),
        (
            {"planner": {**SMOKE["planner"], "cem_kwargs": {"populaton_size": 3}}},
            r"populaton_size",
        ),
        (
            {"planner": {**SMOKE["planner"], "n_segments": 0}},
            r"planner: n_segments \(K\) must be an integer >= 1, got 0",
        ),
        (
            {**SMOKE_IMAGE, "planner": {**SMOKE_IMAGE["planner"], "segment_steps": -1}},
            r"planner: segment_steps \(T\) must be an integer >= 1, got -1",
        ),
        ({"budgets": 300}, r"unknown key \['budgets'\]"),
        ({"vae": TINY_VAE}, r"a VAE encodes image observations, but .* is a state env id"),
        ({"envs": [SMOKE_IMAGE["envs"][0]]}, r"observe images, which need a vae: section"),
        ({"learners": tdm_with(evaluations=["ptp"])}, r"'ptp' plans in a VAE's latent space"),
        ({**SMOKE_IMAGE, "vae": {**TINY_VAE, "path": "x"}}, r"either path .* or a training"),
        ({**SMOKE_IMAGE, "vae": {"samples": 200}}, r"needs \['epochs', 'dynamics_weight'\]"),
        ({**SMOKE_IMAGE, "vae": {**TINY_VAE, "samples": 1}}, r"samples must be an integer >= 2"),
        ({**SMOKE_IMAGE, "vae": {**TINY_VAE, "reward": "sparse"}}, r"reward must be one of"),
        (
            {**SMOKE_IMAGE, "learners": {"mpc": SMOKE["learners"]["mpc"]}},
            r"mpc fits the dynamics of states",
        ),
        # Values, which the learners and the planner check when they are built.
        (
            {"planner": {**SMOKE["planner"], "segment_steps": 30}},
            r"'planning_tdm_valid' cannot be built .*: segment_steps \(T=30\) exceeds the 26",
        ),
        (
            {"learners": tdm_with(hyperparams={"policy_kwargs": {"net_archh": [8]}})},
            r"method 'tdm' rejects its hyperparameters: .*net_archh",
        ),
        (
            {"learners": {"mpc": {**SMOKE["learners"]["mpc"], "hyperparams": {"horizon": 0}}}},
            r"method 'mpc' rejects its hyperparameters: .*horizon",
        ),
        (
            {**SMOKE_IMAGE, "planner": {**SMOKE_IMAGE["planner"], "segment_steps": 30}},
            r"'ptp' cannot be built .*: segment_steps \(T=30\) exceeds the 26",
        ),
    ],
)
def test_bad_configs_fail_before_running(
    tmp_path: Path, changes: dict[str, Any], message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        run_experiment(experiment_file(tmp_path, "bad", **changes), root=tmp_path / "runs")
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize(
    "name", sorted(path.stem for path in (CONFIG_DIR / "experiments").glob("*.yml"))
)
def test_every_packaged_experiment_passes_its_checks(name: str, tmp_path: Path) -> None:
    """Its file, and each run's hyperparameters resolved from the method files (the
    ``default`` and env entries, every key one the method's constructor takes)."""
    experiment = load_experiment(name)
    stand_in_vae = None if experiment.vae is None else {"reward": experiment.vae.reward}
    specs = experiment.runs(tmp_path, vae=stand_in_vae)
    n_runs = len(experiment.learners) * len(experiment.envs) * len(experiment.seeds)
    assert experiment.name == name and len({spec.name for spec in specs}) == n_runs


def test_every_state_evaluation_builds_its_policy_in_the_grids_checks(tmp_path: Path) -> None:
    """Each evaluation of state envs, on each method it runs on, passes the checks: its
    policy (planner included) is built on a probe of the learner, nothing is written."""
    tiny = SMOKE["learners"]["tdm"]["hyperparams"]
    learners = {}
    for method in ("tdm", "td3_her", "sac_her", "mpc"):
        names = [
            name
            for name, evaluation in EVALUATIONS.items()
            if method in evaluation.methods and evaluation.latent_planner is None
        ]
        hyperparams = SMOKE["learners"]["mpc"]["hyperparams"] if method == "mpc" else tiny
        learners[method] = {"method": method, "evaluations": names, "hyperparams": hyperparams}
    path = experiment_file(tmp_path, "every_evaluation", learners=learners)
    specs = load_experiment(path).runs(tmp_path / "runs")
    state_evaluations = {name for name, e in EVALUATIONS.items() if e.latent_planner is None}
    assert {name for spec in specs for name in spec.evaluations} == state_evaluations
    check_grid(specs)
    assert not (tmp_path / "runs").exists()


def test_bad_names_fail_before_running(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"unknown experiment 'nope'"):
        run_experiment("nope", root=tmp_path)
    with pytest.raises(ConfigError, match=r"unknown learner \['tdm2'\]"):
        run_experiment("smoke", root=tmp_path, learners=["tdm2"])
    with pytest.raises(ConfigError, match=r"unknown backend"):
        run_experiment("smoke", root=tmp_path, backend="slurm")
    with pytest.raises(ConfigError, match=r"workers must be >= 1, got 0"):
        run_experiment("smoke", root=tmp_path, workers=0)
    with pytest.raises(ConfigError, match=r"--address joins a Ray cluster"):
        run_experiment("smoke", root=tmp_path, address="127.0.0.1:6379")
    assert not list(tmp_path.iterdir())


def test_a_grid_too_large_for_the_disk_fails_before_running(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**6, 10**6 - 1000, 1000))
    with pytest.raises(ConfigError, match=r"checkpoints need about .* GB free"):
        run_experiment("smoke", root=tmp_path / "runs")
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize(
    ("field", "value"), [("experiment", "another_experiment"), ("hyperparams", {"max_tau": 3})]
)
def test_resuming_another_experiments_or_configs_run_fails_before_running(
    tmp_path: Path, field: str, value: Any
) -> None:
    spec = load_experiment("smoke").runs(tmp_path, learners=["mpc"])[0]
    spec.run_dir.mkdir(parents=True)
    foreign = {**json.loads(json.dumps(spec.fingerprint())), field: value}
    (spec.run_dir / "fingerprint.json").write_text(json.dumps(foreign))
    with pytest.raises(
        ConfigError, match=rf"holds a run of another config \(differs in \['{field}'\]"
    ):
        run_experiment("smoke", root=tmp_path)
    assert not (tmp_path / "smoke" / "tdm").exists()  # no other run started either


def test_list_names_every_packaged_experiment_with_its_grid(capsys: pytest.CaptureFixture) -> None:
    from sb3_ptp.experiments.__main__ import main
    from sb3_ptp.experiments.config import packaged_experiments

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    names = [line.split(":")[0] for line in out.splitlines() if not line.startswith(" ")]
    assert names == packaged_experiments() and "smoke" in names
    smoke = next(line for line in out.splitlines() if line.startswith("smoke:"))
    # every learner's evaluations at the smoke grid's 2 points, 2 episodes each
    n_evaluations = sum(len(learner["evaluations"]) for learner in SMOKE["learners"].values())
    assert smoke.startswith("smoke: 3 learners x 1 envs x 1 seeds = 3 runs of 300 env steps")
    assert f"{n_evaluations * 2 * 2:,} evaluation episodes" in smoke


def test_the_progress_bar_counts_checkpointed_env_steps(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Steps come from each run's ``state.json`` (both backends write it): resumed steps
    count as done, and steps checkpointed while the bar runs show up in it."""
    import io

    from rich.console import Console

    import sb3_ptp.experiments.progress as progress

    monkeypatch.setattr(progress, "POLL_S", 0.05)
    specs = load_experiment("smoke").runs(tmp_path)

    def checkpoint(spec, env_steps: int) -> None:
        spec.run_dir.mkdir(parents=True, exist_ok=True)
        state = {"env_steps": env_steps, "train_wall_s": 1.0}
        (spec.run_dir / "state.json").write_text(json.dumps(state))

    checkpoint(specs[0], 150)  # resumed
    assert progress.grid_env_steps(specs) == (150, 900)
    out = io.StringIO()
    with progress.GridProgress(specs, console=Console(file=out, width=200)):
        checkpoint(specs[1], 300)  # finished while the bar runs
        time.sleep(0.3)
    final = out.getvalue()
    assert "450/900" in final and "1/3 runs" in final, final
    quiet = io.StringIO()
    with progress.GridProgress(specs, enabled=False, console=Console(file=quiet)):
        pass
    assert quiet.getvalue() == ""
