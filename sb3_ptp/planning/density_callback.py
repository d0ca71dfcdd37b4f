"""Fitting a :class:`~sb3_ptp.planning.density.SubgoalDensity` while a model trains: an SB3
callback that refits the flow on the replay buffer's achieved goals every so many steps
and saves it next to the model's checkpoints, so a planner can load the density that goes
with a checkpoint."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_ptp.common.validation import is_whole_number
from sb3_ptp.planning.density import MAX_FIT_POINTS, SubgoalDensity, fit_points
from sb3_ptp.planning.space import has_filled_buffer, replay_buffer_states


class DensityCheckpointCallback(BaseCallback):
    """Refit a density of the seen goals every ``save_freq`` calls and save it as
    ``<save_path>/<name_prefix>_<num_timesteps>_steps.pt`` (and ``.json``), the naming of
    SB3's ``CheckpointCallback``, so the density of a checkpoint lies beside it.

    Each fit starts afresh (``SubgoalDensity.fit``), on up to ``max_points`` distinct
    achieved goals of the replay buffer; it runs between rollouts, so training waits for
    it (a few seconds for a small flow). The last density is :attr:`density`.

    :param save_freq: fit every this many calls of the callback (env steps / n_envs, as
        ``CheckpointCallback``)
    :param save_path: the folder of the densities
    :param name_prefix: prefix of the file names
    :param density_kwargs: arguments of :class:`SubgoalDensity`
    :param fit_kwargs: arguments of :meth:`SubgoalDensity.fit`
    :param max_points: the most goals a fit uses
    :raises ValueError: for ``save_freq`` not a positive integer
    """

    def __init__(
        self,
        save_freq: int,
        save_path: str | Path,
        name_prefix: str = "density",
        density_kwargs: dict[str, Any] | None = None,
        fit_kwargs: dict[str, Any] | None = None,
        max_points: int = MAX_FIT_POINTS,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if not (is_whole_number(save_freq) and save_freq >= 1):
            raise ValueError(f"save_freq must be an integer >= 1, got {save_freq}")
        self.save_freq = int(save_freq)
        self.save_path = Path(save_path)
        self.name_prefix = name_prefix
        self.density_kwargs = dict(density_kwargs or {})
        self.fit_kwargs = dict(fit_kwargs or {})
        self.max_points = max_points
        self.density: SubgoalDensity | None = None

    def density_path(self) -> Path:
        """Where the density of the model's current step is saved."""
        return self.save_path / f"{self.name_prefix}_{self.num_timesteps}_steps.pt"

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq or not has_filled_buffer(self.model):
            return True
        goals = replay_buffer_states(self.model)["achieved_goal"]
        goals = fit_points(goals, np.random.default_rng(self.num_timesteps), self.max_points)
        density = SubgoalDensity(**self.density_kwargs)
        report = density.fit(goals, **self.fit_kwargs)
        path = density.save(self.density_path())
        self.density = density
        self.logger.record("density/validation_log_prob", max(report.validation_log_prob))
        if self.verbose >= 1:
            print(f"Saving density to {path}")
        return True
