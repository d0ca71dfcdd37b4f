"""Checks of a whole grid before any of its runs starts: every run directory belongs to
this grid's config, and the checkpoints fit on the disk."""

from __future__ import annotations

import inspect
import shutil
from pathlib import Path
from typing import Any

from sb3_ptp.experiments.checkpoints import RunDirectory
from sb3_ptp.experiments.config import ConfigError, RunSpec
from sb3_ptp.experiments.latent import make_env, run_vae
from sb3_ptp.experiments.registry import METHODS

#: Bytes a saved model takes per parameter: float32 weights and Adam's two moments.
MODEL_BYTES_PER_PARAMETER = 3 * 4
#: Transitions of the replay buffer built to measure a transition's bytes.
PROBE_SIZE = 1000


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


def checkpoint_nbytes(spec: RunSpec) -> tuple[int, int]:
    """Bytes of one saved replay buffer and of one saved model of ``spec``'s learner,
    from a learner built with its hyperparameters and a buffer of :data:`PROBE_SIZE`
    transitions (scaled to ``buffer_size``; allocating the real one could fail)."""
    env = make_env(spec, spec.env_id, run_vae(spec))
    method = METHODS[spec.method]
    if "buffer_size" in method.accepted():  # an SB3 off-policy learner
        probe = {**spec.hyperparams, "buffer_size": PROBE_SIZE}
        model = method.build(env, spec.seed, None, **probe)
        buffer = _arrays_nbytes(model.replay_buffer) * _buffer_size(spec) // PROBE_SIZE
        parameters = sum(p.numel() for p in model.policy.parameters())
    else:
        model = method.build(env, spec.seed, None, **spec.hyperparams)
        buffer = model.replay_buffer_nbytes(spec.eval_steps[-1])
        parameters = sum(p.numel() for p in model.dynamics.parameters())
    env.close()
    return buffer, parameters * MODEL_BYTES_PER_PARAMETER


def needed_nbytes(specs: list[RunSpec]) -> int:
    """Bytes the unfinished runs will add: the latest buffer (written before the older
    one is removed: two at a time) and a model per remaining evaluation point."""
    sizes: dict[tuple[str, str, str], tuple[int, int]] = {}
    total = 0
    for spec in specs:
        state = RunDirectory(spec).state()
        remaining = [s for s in spec.eval_steps if state is None or s > state.env_steps]
        if not remaining:
            continue
        key = (spec.learner, spec.method, spec.env_id)
        if key not in sizes:
            sizes[key] = checkpoint_nbytes(spec)
        buffer, model = sizes[key]
        total += 2 * buffer + len(remaining) * model
    return total


def _existing_parent(path: Path) -> Path:
    while not path.exists():
        path = path.parent
    return path


def check_grid(specs: list[RunSpec]) -> None:
    """:raises ConfigError: if a run directory holds another experiment's or config's run,
    or the checkpoints would not fit on the disk of the runs' root"""
    for spec in specs:
        RunDirectory(spec).check_fingerprint()
    if not specs:
        return
    root = _existing_parent(Path(specs[0].root))
    needed, free = needed_nbytes(specs), shutil.disk_usage(root).free
    if needed > free:
        raise ConfigError(
            f"the grid's checkpoints need about {needed / 1e9:.2f} GB (replay buffers of "
            f"buffer_size transitions and models), and {root} has {free / 1e9:.2f} GB free: "
            "lower buffer_size, the grid, or use another --root"
        )
