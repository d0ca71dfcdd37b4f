"""The coordinates a CEM planner searches in: the sub-goals themselves, or the base space
of a learned density of seen states.

CEM (:mod:`sb3_ptp.planning.cem`) optimizes flat vectors and knows nothing of sub-goals.
A planner hands it an objective and a validity check on sub-goals; these objects say how
CEM's vectors become sub-goals:

- :class:`SubgoalCoordinates`: CEM's vectors are the sub-goals, every candidate passed
  through the space's ``project`` (paper Section 4), CEM refitting its Gaussian to the
  projected points. The paper's search.
- :class:`DensityCoordinates`: CEM's vectors are base points of the space's
  :class:`~sb3_ptp.planning.density.SubgoalDensity`, searched from ``N(0, I)`` without
  bounds; every sub-goal is the flow's image of its base point, the objective and the
  validity check see the images, the elites are fitted in the base space. The density in
  place of the projection: the paper's Section 6 future work.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from sb3_ptp.common.row_cache import rows_once
from sb3_ptp.planning.cem import Objective, Transform, Validity
from sb3_ptp.planning.space import SubgoalSpace
from sb3_ptp.planning.starts import Start


class SubgoalCoordinates:
    """CEM over flat vectors of ``n_subgoals`` sub-goals, projected by the space.

    :param space: the bound sub-goal space
    :param n_subgoals: sub-goals per candidate
    :param prior_mean: centre of CEM's Gaussian where the space has no bounds, per sub-goal
    :param prior_std: its spread, per sub-goal (None: CEM's default)
    """

    def __init__(
        self,
        space: SubgoalSpace,
        n_subgoals: int,
        prior_mean: float | np.ndarray = 0.0,
        prior_std: float | np.ndarray | None = None,
    ) -> None:
        self.space = space
        self.n_subgoals = n_subgoals
        self.prior_mean = prior_mean
        self.prior_std = prior_std

    def tile(self, x: float | np.ndarray | None) -> np.ndarray | None:
        """A per-sub-goal setting repeated for every sub-goal of a flat candidate."""
        if x is None:
            return None
        return np.tile(np.broadcast_to(x, self.space.goal_dim), self.n_subgoals)

    def cem_settings(self) -> dict[str, Any]:
        """:class:`~sb3_ptp.planning.cem.CEM`'s bounds and prior for these coordinates."""
        return dict(
            low=self.tile(self.space.low),
            high=self.tile(self.space.high),
            prior_std=self.tile(self.prior_std),
            prior_mean=self.tile(self.prior_mean),
        )

    @property
    def transform(self) -> Transform | None:
        """The space's projection on flat candidates (None without one)."""
        space = self.space
        if space.project is None:
            return None
        dim = self.n_subgoals * space.goal_dim
        return lambda x: space.project_points(x.reshape(-1, space.goal_dim)).reshape(-1, dim)

    def objective(self, objective: Objective) -> Objective:
        """``objective`` on sub-goals as CEM scores its vectors."""
        return objective

    def validity(self, is_valid: Validity | None) -> Validity | None:
        """``is_valid`` on sub-goals as CEM checks its vectors."""
        return is_valid

    def start(self, start: Start) -> Start:
        """A start given in sub-goal space, in these coordinates."""
        return start

    def subgoals(self, solution: np.ndarray) -> np.ndarray:
        """The flat sub-goals of CEM's solution."""
        return solution


class DensityCoordinates(SubgoalCoordinates):
    """CEM over the base space of the space's density: ``N(0, I)``, no bounds, each
    sub-goal the flow's image of its block of the vector (clipped to the space's bounds
    where it has them, so that no sub-goal leaves them).

    A start given in sub-goal space (a warm start, a graph's path, seen states) is mapped
    with the flow's inverse; a spread given in sub-goal units is read in base units by the
    data's scale, which the flow was fit on (:attr:`SubgoalDensity.scale`).

    :param space: the bound sub-goal space, with a fitted density
    :param n_subgoals: sub-goals per candidate
    :param cache: map each base point once per search (off: map every time it is seen;
        both give the same plans up to float32 rounding)
    """

    def __init__(self, space: SubgoalSpace, n_subgoals: int, cache: bool = True) -> None:
        super().__init__(space, n_subgoals, prior_mean=0.0, prior_std=1.0)
        if space.density is None or not space.density.fitted:
            raise ValueError("DensityCoordinates need a sub-goal space with a fitted density")
        self.density = space.density
        #: with ``cache``, each base point's image is computed once per search: CEM checks
        #: a population, redraws the invalid sub-goals and scores the valid candidates,
        #: and each of these would otherwise run the flow on the same points again
        self.cache = cache
        self._images: dict[bytes, np.ndarray] = {}

    def _images_of(self, base_points: np.ndarray) -> np.ndarray:
        """The flow's images of ``(m, goal_dim)`` base points, each computed once per
        search where ``cache`` is on."""
        if not self.cache:
            return self.density.to_subgoals(base_points)
        points = np.ascontiguousarray(base_points, dtype=float)
        return rows_once(self._images, points, self.density.to_subgoals)

    def cem_settings(self) -> dict[str, Any]:
        return dict(
            low=None,
            high=None,
            prior_mean=self.tile(self.prior_mean),
            prior_std=self.tile(self.prior_std),
        )

    @property
    def transform(self) -> Transform | None:
        return None

    def to_subgoals(self, base: np.ndarray) -> np.ndarray:
        """Flat base vectors ``(..., n_subgoals * goal_dim)`` as flat sub-goals."""
        d = self.space.goal_dim
        points = self._images_of(base.reshape(-1, d))
        if self.space.bounded:
            points = np.clip(points, self.space.low, self.space.high)
        return points.reshape(base.shape)

    def to_base(self, subgoals: np.ndarray) -> np.ndarray:
        """Flat sub-goals as flat base vectors (the inverse of :meth:`to_subgoals` inside
        the bounds)."""
        d = self.space.goal_dim
        return self.density.to_base(subgoals.reshape(-1, d)).reshape(subgoals.shape)

    def objective(self, objective: Objective) -> Objective:
        return lambda base: objective(self.to_subgoals(base))

    def validity(self, is_valid: Validity | None) -> Validity | None:
        if is_valid is None:
            return None
        return lambda base: is_valid(self.to_subgoals(base))

    def start(self, start: Start) -> Start:
        self._images.clear()  # a new search: its draws are new points
        mean = None if start.mean is None else self.to_base(np.asarray(start.mean, float))
        std = start.std
        if std is not None:
            std = np.broadcast_to(std, self.n_subgoals * self.space.goal_dim) / self.tile(
                self.density.scale
            )
        population = start.population
        if population is not None:
            population = self.to_base(np.asarray(population, float))
        return replace(start, mean=mean, std=std, population=population)

    def subgoals(self, solution: np.ndarray) -> np.ndarray:
        return self.to_subgoals(solution)


def search_coordinates(
    space: SubgoalSpace,
    n_subgoals: int,
    prior_mean: float | np.ndarray = 0.0,
    prior_std: float | np.ndarray | None = None,
) -> SubgoalCoordinates:
    """The coordinates CEM searches ``n_subgoals`` sub-goals of ``space`` in: the density's
    base space where the space has one, else the sub-goals themselves (with the start's
    ``prior_mean`` and ``prior_std``)."""
    if space.density is not None:
        return DensityCoordinates(space, n_subgoals)
    return SubgoalCoordinates(space, n_subgoals, prior_mean, prior_std)
