"""Checks of a whole grid before any of its runs starts: every run directory belongs to
this grid's config, every learner and planner takes its arguments, and the checkpoints
fit on the disk."""

from __future__ import annotations

import inspect
import shutil
import tempfile
from pathlib import Path
from typing import Any

from sb3_ptp.experiments.checkpoints import RunDirectory
from sb3_ptp.experiments.config import ConfigError, RunSpec
from sb3_ptp.experiments.latent import make_env, run_vae
from sb3_ptp.experiments.registry import ENVS, EVALUATIONS, METHODS
from sb3_ptp.vae import ConvVAE

#: Transitions of the replay buffer built to measure a transition's bytes.
PROBE_SIZE = 1000
#: Env steps the probe of a learner takes before its evaluations' policies are built on
#: it (a graph planner needs states in the replay buffer).
PROBE_STEPS = 8


def _arrays_nbytes(value: Any) -> int:
    """Bytes of the numpy arrays in an object's attributes (dicts of arrays included)."""
    total = 0
    for item in vars(value).values():
        for array in item.values() if isinstance(item, dict) else [item]:
            total += getattr(array, "nbytes", 0)
    return total


def _buffer_size(spec: RunSpec) -> int:
    """The replay buffer's size: the hyperparameter, else the constructor's default."""
    if "buffer_size" in spec.hyperparams:
        return int(spec.hyperparams["buffer_size"])
    for function in METHODS[spec.method].signatures:
        parameter = inspect.signature(function).parameters.get("buffer_size")
        if parameter is not None:
            return int(parameter.default)
    raise ConfigError(f"{spec.name}: no buffer_size to size its checkpoints by")


def _probe_model(spec: RunSpec, env: Any, **hyperparams: Any) -> Any:
    """``spec``'s learner built on ``env`` with ``hyperparams``.

    :raises ConfigError: naming the run if its method rejects them (a bad value, or a bad
        key inside ``policy_kwargs``)
    """
    try:
        return METHODS[spec.method].new(env, spec.seed, None, **hyperparams)
    except (ValueError, TypeError) as error:
        raise ConfigError(
            f"{spec.name}: method {spec.method!r} rejects its hyperparameters: {error}"
        ) from error


def _check_policies(spec: RunSpec, model: Any, vae: ConvVAE | None) -> None:
    """:raises ConfigError: if an evaluation of ``spec`` cannot build its policy (the
    experiment's ``planner`` arguments rejected by the planner) on ``model``"""
    for name in spec.evaluations:
        try:
            EVALUATIONS[name].policy(model, ENVS[spec.env_id], spec.planner, spec.seed, vae)
        except (ValueError, TypeError) as error:
            raise ConfigError(
                f"{spec.name}: evaluation {name!r} cannot be built (the experiment's "
                f"planner: section, or the learner's hyperparams): {error}"
            ) from error


def probe(spec: RunSpec, vae: ConvVAE | None = None) -> tuple[int, int]:
    """Build ``spec``'s learner, let it take :data:`PROBE_STEPS` env steps and build each
    evaluation's policy on it, as its run will (so that a bad value fails now, not at the
    run's first evaluation); return the bytes of one saved replay buffer (from a buffer
    of :data:`PROBE_SIZE` transitions, scaled to ``buffer_size``: allocating the real one
    could fail) and of one saved model (this one, saved to a temporary file, plus the
    optimizer's moments that training adds).

    :param vae: the VAE the run sees (default: the experiment's saved one)
    """
    vae = vae if vae is not None else run_vae(spec)
    env = make_env(spec, spec.env_id, vae)
    method = METHODS[spec.method]
    if "buffer_size" in method.accepted():  # an SB3 off-policy learner
        model = _probe_model(spec, env, **{**spec.hyperparams, "buffer_size": PROBE_SIZE})
        buffer = _arrays_nbytes(model.replay_buffer) * _buffer_size(spec) // PROBE_SIZE
        # Adam's two float32 moments per parameter, saved once the first update made them
        moments = 2 * 4 * sum(p.numel() for p in model.policy.parameters())
    else:
        model = _probe_model(spec, env, **spec.hyperparams)
        buffer, moments = model.replay_buffer_nbytes(spec.eval_steps[-1]), 0
    try:
        model.learn(PROBE_STEPS)
    except (ValueError, TypeError) as error:
        raise ConfigError(f"{spec.name}: method {spec.method!r} fails to learn: {error}") from error
    _check_policies(spec, model, vae)
    env.close()
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / method.model_file
        model.save(path)
        return buffer, path.stat().st_size + moments


def needed_nbytes(specs: list[RunSpec], vae: ConvVAE | None = None) -> int:
    """Bytes the unfinished runs will add: the latest buffer (written before the older
    one is removed: two at a time) and a model per remaining evaluation point. Probes
    (:func:`probe`) each learner of an unfinished run once per env."""
    sizes: dict[tuple[str, str, str], tuple[int, int]] = {}
    total = 0
    for spec in specs:
        state = RunDirectory(spec).state()
        remaining = [s for s in spec.eval_steps if state is None or s > state.env_steps]
        if not remaining:
            continue
        key = (spec.learner, spec.method, spec.env_id)
        if key not in sizes:
            sizes[key] = probe(spec, vae)
        buffer, model = sizes[key]
        total += 2 * buffer + len(remaining) * model
    return total


def _existing_parent(path: Path) -> Path:
    while not path.exists():
        path = path.parent
    return path


def check_grid(specs: list[RunSpec], vae: ConvVAE | None = None) -> None:
    """Check a grid before any of its runs starts.

    :param vae: the VAE the runs see (default: the experiment's saved one; an untrained
        one of its config checks a grid before its VAE is trained)
    :raises ConfigError: if a run directory holds another experiment's or config's run, a
        learner or planner rejects its arguments, or the checkpoints would not fit on the
        disk of the runs' root"""
    for spec in specs:
        RunDirectory(spec).check_fingerprint()
    if not specs:
        return
    root = _existing_parent(Path(specs[0].root))
    vae = vae if vae is not None else run_vae(specs[0])  # the experiment's one VAE, loaded once
    needed, free = needed_nbytes(specs, vae), shutil.disk_usage(root).free
    if needed > free:
        raise ConfigError(
            f"the grid's checkpoints need about {needed / 1e9:.2f} GB (replay buffers of "
            f"buffer_size transitions and models), and {root} has {free / 1e9:.2f} GB free: "
            "lower buffer_size, the grid, or use another --root"
        )
