"""One run of a grid: train in chunks between the evaluation points, evaluate every
evaluation of the learner on the same model there, checkpoint, and go on from the last
checkpoint when the run was interrupted."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv

from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.experiments.checkpoints import RunDirectory
from sb3_ptp.experiments.config import RunSpec
from sb3_ptp.experiments.latent import EpisodeTrueStates, make_env, run_vae
from sb3_ptp.experiments.metrics import METRICS, summarize
from sb3_ptp.experiments.registry import ENVS, EVALUATIONS, METHODS
from sb3_ptp.vae import ConvVAE
from sb3_ptp.vae.wrapper import load_buffer_states, save_buffer_states

#: Offset of the test envs' seeds from the run's seed (as the benchmarks use).
TEST_SEED_OFFSET = 10_000

#: ``on_checkpoint(rows, checkpoint_dir)``, called after each checkpoint is complete.
CheckpointHook = Callable[[list[dict[str, Any]], Path], None]


@dataclass(frozen=True)
class RunResult:
    """What a run did in this process.

    :param name: ``learner/env/seed<k>``
    :param resumed_from: env steps of the checkpoint it started from (0: from scratch)
    :param env_steps: env steps of its last checkpoint
    :param wall_s: seconds this process spent on it
    """

    name: str
    resumed_from: int
    env_steps: int
    wall_s: float


@dataclass
class Checkpoint:
    """A run's saved model, loaded with its replay buffer and (image runs) its env's true
    states of the buffer's latents, as its evaluations saw it: ready to be evaluated, or
    trained on with ``model.learn(..., reset_num_timesteps=False)``.

    :param spec: the run's config, read from its fingerprint
    :param model: the learner at the checkpoint
    :param vae: the experiment's VAE (image envs), else None
    """

    spec: RunSpec
    model: Any
    vae: ConvVAE | None


def saved_spec(run: str | Path) -> RunSpec | None:
    """The config a run directory was made with, read from its fingerprint (None: none)."""
    run = Path(run)
    if not (run / "fingerprint.json").exists():
        return None
    root = str(run.parents[3])  # <root>/<experiment>/<learner>/<env>/seed<k>
    fingerprint = json.loads((run / "fingerprint.json").read_text())
    return RunSpec.from_dict({**fingerprint, "eval_steps": [], "root": root})


def load_checkpoint(run: str | Path) -> Checkpoint | None:
    """The model and replay buffer of a run's last checkpoint (the only one that keeps
    its buffer), for evaluating it again or training on; None when they were not kept
    (results kept without their models keep the CSV, state and fingerprint only)."""
    spec = saved_spec(run)
    if spec is None:
        return None
    directory = RunDirectory(spec)
    state = directory.state()
    if state is None:
        return None
    model_path = directory.model_path(state.env_steps)
    buffer_path = directory.buffer_path(state.env_steps)
    if not (model_path.exists() and buffer_path.exists()):
        return None
    vae = run_vae(spec)
    env = make_env(spec, spec.env_id, vae, seed=spec.seed)
    model = restore_model(directory, state.env_steps, env, vae, None)
    return Checkpoint(spec, model, vae)


def restore_model(
    run: RunDirectory,
    env_steps: int,
    env: VecEnv,
    vae: ConvVAE | None,
    tensorboard_log: str | None,
) -> Any:
    """The model of the checkpoint at ``env_steps`` on ``env``, with its replay buffer and
    (image runs with the true-state reward) ``env``'s true states of the buffer's latents:
    what a resumed run and a loaded checkpoint both train on."""
    model = run.method.load(str(run.model_path(env_steps)), env, tensorboard_log)
    model.load_replay_buffer(run.buffer_path(env_steps))
    if vae is not None:
        load_buffer_states(env, run.latent_states_path(env_steps))
    return model


def evaluate(
    spec: RunSpec,
    name: str,
    model: Any,
    eval_env: VecEnv,
    train_wall_s: float,
    vae: ConvVAE | None = None,
) -> dict[str, Any]:
    """One CSV row: evaluation ``name`` of ``model`` on the test task (``vae``: the
    experiment's, for image envs)."""
    suite = ENVS[spec.env_id]
    seed = TEST_SEED_OFFSET + spec.seed
    policy, kwargs = EVALUATIONS[name].policy(model, suite, spec.planner, seed, vae)
    start = time.perf_counter()
    scores = evaluate_goal_policy(
        policy, eval_env, spec.episodes, seed=seed, final_info_keys=(suite.distance_key,), **kwargs
    )
    if isinstance(eval_env, EpisodeTrueStates):  # the oracle's input: states, not latents
        n = scores["n_episodes"]
        scores = {**scores, "starts": eval_env.starts[:n], "goals": eval_env.goals[:n]}
    return {
        "env_steps": int(model.num_timesteps),
        "evaluation": name,
        "n_episodes": scores["n_episodes"],
        **summarize(scores, suite.distance_key, suite.oracle_steps),
        "train_wall_s": round(train_wall_s, 2),
        "eval_wall_s": round(time.perf_counter() - start, 2),
    }


def run_one(spec: RunSpec, on_checkpoint: CheckpointHook | None = None) -> RunResult:
    """Train and evaluate one run up to its budget, from its last checkpoint if it has one.

    Each chunk is ``model.learn(steps, reset_num_timesteps=False)`` up to the next
    evaluation point, so a checkpoint holds every transition of the env steps it claims
    and a resumed run repeats none (a new episode starts there; random streams are not
    restored).
    """
    started = time.perf_counter()
    run = RunDirectory(spec)
    state = run.start()
    if run.finished(state):  # nothing left to train or evaluate: load nothing
        steps = spec.eval_steps[-1]
        return RunResult(spec.name, steps, steps, time.perf_counter() - started)
    method, suite = METHODS[spec.method], ENVS[spec.env_id]
    vae = run_vae(spec)
    env = make_env(spec, spec.env_id, vae, seed=spec.seed)
    eval_env = make_env(spec, suite.test_id, vae, seed=TEST_SEED_OFFSET + spec.seed)
    if suite.images:
        eval_env = EpisodeTrueStates(eval_env)
    log = str(run.tensorboard_dir)
    if state is None:
        model, train_wall_s = method.new(env, spec.seed, log, **spec.hyperparams), 0.0
    else:
        model, train_wall_s = restore_model(run, state.env_steps, env, vae, log), state.train_wall_s
    resumed_from = int(model.num_timesteps)
    logger = configure(str(run.tensorboard_dir / "evaluation"), ["tensorboard"])
    for steps in spec.eval_steps:
        if steps <= model.num_timesteps:
            continue  # evaluated before the interruption
        start = time.perf_counter()
        model.learn(steps - model.num_timesteps, reset_num_timesteps=False)
        train_wall_s += time.perf_counter() - start
        if model.num_timesteps != steps:
            raise RuntimeError(f"{spec.name}: trained to {model.num_timesteps}, not {steps}")
        rows = [
            evaluate(spec, name, model, eval_env, train_wall_s, vae) for name in spec.evaluations
        ]
        if vae is not None:  # before the commit, which names the checkpoint complete
            save_buffer_states(env, model.replay_buffer, run.latent_states_path(steps))
        folder = run.commit(model, rows, train_wall_s)
        for row in rows:
            for metric in METRICS:
                if row[metric] is not None:
                    logger.record(f"{row['evaluation']}/{metric}", row[metric])
        logger.dump(steps)
        if on_checkpoint is not None:
            on_checkpoint(rows, folder)
    logger.close()
    env.close()
    eval_env.close()
    return RunResult(
        spec.name, resumed_from, int(model.num_timesteps), time.perf_counter() - started
    )
