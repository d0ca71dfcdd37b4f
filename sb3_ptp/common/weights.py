"""Saving a torch module as two files, its weights (``.pt``) and its config (``.json``), and
reading them back safely: the weights with ``torch.load(weights_only=True)``, which runs
no pickled code, the config as plain JSON. The VAE and the sub-goal density save so."""

from __future__ import annotations

import json
import pickle
from dataclasses import asdict
from pathlib import Path
from typing import Any, TypeVar

import torch as th

Config = TypeVar("Config")


def save_weights(module: th.nn.Module, config: Any, path: str | Path) -> Path:
    """Write ``<path>.pt`` (the state dict) and ``<path>.json`` (the dataclass ``config``);
    returns the ``.pt`` path."""
    path = Path(path).with_suffix(".pt")
    path.parent.mkdir(parents=True, exist_ok=True)
    th.save(module.state_dict(), path)
    path.with_suffix(".json").write_text(json.dumps(asdict(config), indent=2))
    return path


def read_config(path: str | Path, config_class: type[Config], what: str) -> Config:
    """The config saved beside ``<path>.pt``.

    :param what: the name of what was saved, for the errors
    :raises ValueError: if it is missing or does not make a ``config_class``
    """
    config_path = Path(path).with_suffix(".json")
    try:
        return config_class(**json.loads(config_path.read_text()))
    except (OSError, ValueError, TypeError) as error:
        raise ValueError(f"cannot read the {what} config {config_path}: {error}") from error


def load_weights(module: th.nn.Module, path: str | Path, what: str) -> th.nn.Module:
    """``module`` with the weights of ``<path>.pt`` (read with ``weights_only=True``), in
    eval mode.

    :raises ValueError: if they are missing, unreadable, or do not fit ``module``
    """
    path = Path(path).with_suffix(".pt")
    try:
        state = th.load(path, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError, ValueError, pickle.UnpicklingError) as error:
        raise ValueError(f"cannot read the {what} weights {path}: {error}") from error
    try:
        module.load_state_dict(state)
    except (RuntimeError, TypeError) as error:
        raise ValueError(
            f"the {what} weights {path} do not match its config {path.with_suffix('.json')}: "
            f"{error}"
        ) from error
    return module.eval()
