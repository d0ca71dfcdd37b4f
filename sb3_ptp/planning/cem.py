"""Cross-entropy method (De Boer et al., 2005), the optimizer of the paper's Section 3.

Generic and batched: every iteration draws the whole population and scores it with one
call of the objective, so a neural objective runs one forward pass per iteration. It
knows nothing of sub-goals; ``sb3_ptp.planning.wrapper`` builds the sub-goal problem on it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

Objective = Callable[[np.ndarray], np.ndarray]
Transform = Callable[[np.ndarray], np.ndarray]
Validity = Callable[[np.ndarray], np.ndarray]


@dataclass
class CEMResult:
    """Outcome of one CEM run.

    :param solution: the best candidate scored in any iteration, shape ``(dim,)``
        (after ``transform``, i.e. the point that was actually scored)
    :param value: its objective value
    :param mean: the final sampling mean, shape ``(dim,)``
    :param std: the final sampling standard deviation, shape ``(dim,)``
    :param elite_values: mean objective value of the elites, one entry per iteration
    """

    solution: np.ndarray
    value: float
    mean: np.ndarray
    std: np.ndarray
    elite_values: list[float] = field(default_factory=list)


class CEM:
    """Maximize a batched objective over ``R^dim`` with the cross-entropy method.

    The sampling distribution is a diagonal Gaussian. Without a starting mean, the
    first population is uniform over the bounds (when given) or drawn from the Gaussian
    prior ``N(prior_mean, prior_std^2)``. Each iteration keeps the ``elite_fraction``
    best candidates and refits the Gaussian to them, blended with the previous one by
    ``smoothing`` (``new = smoothing * old + (1 - smoothing) * elite fit``).

    :param dim: dimension of the search space
    :param population_size: candidates per iteration
    :param n_iterations: number of iterations
    :param elite_fraction: fraction of the population kept as elites
    :param smoothing: weight of the previous distribution in each update, in ``[0, 1)``
    :param low: lower bounds (scalar or ``(dim,)``); candidates are clipped to them
    :param high: upper bounds (scalar or ``(dim,)``)
    :param prior_mean: mean of the Gaussian prior used without bounds (default 0)
    :param prior_std: standard deviation of the prior, and the spread of a warm start
        (default: a quarter of the bounds' width, or 1.0 without bounds)
    :param min_std: floor on the standard deviation, to keep exploring
    :param max_resample_rounds: how often invalid candidates are redrawn per iteration
        before they are scored ``-inf``
    :param seed: seed of the random generator
    """

    def __init__(
        self,
        dim: int,
        population_size: int = 1000,
        n_iterations: int = 15,
        elite_fraction: float = 0.05,
        smoothing: float = 0.0,
        low: float | np.ndarray | None = None,
        high: float | np.ndarray | None = None,
        prior_mean: float | np.ndarray = 0.0,
        prior_std: float | np.ndarray | None = None,
        min_std: float = 1e-3,
        max_resample_rounds: int = 10,
        seed: int | None = None,
    ) -> None:
        if dim < 1:
            raise ValueError(f"dim must be >= 1, got {dim}")
        if population_size < 2:
            raise ValueError(f"population_size must be >= 2, got {population_size}")
        if n_iterations < 1:
            raise ValueError(f"n_iterations must be >= 1, got {n_iterations}")
        if not 0.0 < elite_fraction <= 1.0:
            raise ValueError(f"elite_fraction must be in (0, 1], got {elite_fraction}")
        if not 0.0 <= smoothing < 1.0:
            raise ValueError(f"smoothing must be in [0, 1), got {smoothing}")
        if (low is None) != (high is None):
            raise ValueError("give both low and high, or neither")
        self.dim = dim
        self.population_size = population_size
        self.n_iterations = n_iterations
        self.n_elites = max(1, round(elite_fraction * population_size))
        self.smoothing = smoothing
        self.low = None if low is None else np.broadcast_to(np.asarray(low, float), (dim,))
        self.high = None if high is None else np.broadcast_to(np.asarray(high, float), (dim,))
        bounds_finite = self.low is None or np.isfinite([self.low, self.high]).all()
        if not bounds_finite:
            raise ValueError("bounds must be finite; use a Gaussian prior for unbounded spaces")
        if self.low is not None and (self.low >= self.high).any():
            raise ValueError("every lower bound must be below its upper bound")
        self.prior_mean = np.broadcast_to(np.asarray(prior_mean, float), (dim,)).copy()
        if prior_std is None:
            prior_std = 1.0 if self.low is None else (self.high - self.low) / 4.0
        self.prior_std = np.broadcast_to(np.asarray(prior_std, float), (dim,)).copy()
        self.min_std = min_std
        self.max_resample_rounds = max_resample_rounds
        self.rng = np.random.default_rng(seed)

    def _clip(self, candidates: np.ndarray) -> np.ndarray:
        if self.low is None:
            return candidates
        return np.clip(candidates, self.low, self.high)

    def _sample(self, mean: np.ndarray | None, std: np.ndarray, n: int) -> np.ndarray:
        if mean is None:
            if self.low is not None:
                return self.rng.uniform(self.low, self.high, size=(n, self.dim))
            mean = self.prior_mean
        return self._clip(mean + std * self.rng.standard_normal((n, self.dim)))

    def _draw_valid(
        self,
        mean: np.ndarray | None,
        std: np.ndarray,
        transform: Transform | None,
        is_valid: Validity | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """A population (transformed) and its validity mask; invalid members are redrawn
        up to ``max_resample_rounds`` times. Where ``is_valid`` judges blocks of a
        candidate (shape ``(n, blocks)``, e.g. one per sub-goal), only the invalid blocks
        are redrawn, so long candidates of many blocks still become valid."""
        candidates = self._apply(transform, self._sample(mean, std, self.population_size))
        if is_valid is None:
            return candidates, np.ones(len(candidates), dtype=bool)
        valid = self._validity(is_valid, candidates)
        for _ in range(self.max_resample_rounds):
            invalid = ~valid if valid.ndim == 1 else ~valid.all(axis=1)
            n_invalid = int(invalid.sum())
            if n_invalid == 0:
                break
            redrawn = self._apply(transform, self._sample(mean, std, n_invalid))
            if valid.ndim == 2:
                blocks = valid.shape[1]
                keep = valid[invalid][:, :, None]
                old = candidates[invalid].reshape(n_invalid, blocks, -1)
                redrawn = np.where(keep, old, redrawn.reshape(n_invalid, blocks, -1))
                redrawn = redrawn.reshape(n_invalid, self.dim)
            candidates[invalid] = redrawn
            valid[invalid] = self._validity(is_valid, redrawn)
        return candidates, valid if valid.ndim == 1 else valid.all(axis=1)

    def _given_population(
        self, population: np.ndarray, transform: Transform | None, is_valid: Validity | None
    ) -> tuple[np.ndarray, np.ndarray]:
        population = np.array(population, dtype=float)  # a copy: a warm start goes in
        if population.ndim != 2 or population.shape[1] != self.dim or len(population) < 1:
            raise ValueError(
                f"init_population must have shape (n >= 1, {self.dim}), got {population.shape}"
            )
        candidates = self._apply(transform, self._clip(population))
        if is_valid is None:
            return candidates, np.ones(len(candidates), dtype=bool)
        valid = self._validity(is_valid, candidates)
        return candidates, valid if valid.ndim == 1 else valid.all(axis=1)

    def _apply(self, transform: Transform | None, candidates: np.ndarray) -> np.ndarray:
        if transform is None:
            return candidates
        out = np.asarray(transform(candidates), dtype=float)
        if out.shape != candidates.shape:
            raise ValueError(
                f"transform must keep the candidates' shape {candidates.shape}, got {out.shape}"
            )
        return out

    def _validity(self, is_valid: Validity, candidates: np.ndarray) -> np.ndarray:
        valid = np.asarray(is_valid(candidates), dtype=bool)
        n = len(candidates)
        blocks_fit = valid.ndim == 2 and valid.shape[0] == n and self.dim % valid.shape[1] == 0
        if valid.shape != (n,) and not blocks_fit:
            raise ValueError(
                f"is_valid must return shape ({n},), or ({n}, blocks) with blocks dividing "
                f"dim={self.dim}, got {valid.shape}"
            )
        return valid

    @staticmethod
    def _evaluate(objective: Objective, candidates: np.ndarray) -> np.ndarray:
        values = np.asarray(objective(candidates), dtype=float)
        if values.shape != (len(candidates),):
            raise ValueError(
                f"objective must return shape ({len(candidates)},), got {values.shape}"
            )
        if np.isnan(values).any():
            raise FloatingPointError(
                f"objective returned NaN for {int(np.isnan(values).sum())} of "
                f"{len(values)} candidates"
            )
        return values

    def optimize(
        self,
        objective: Objective,
        init_mean: np.ndarray | None = None,
        init_std: np.ndarray | float | None = None,
        transform: Transform | None = None,
        is_valid: Validity | None = None,
        init_population: np.ndarray | None = None,
    ) -> CEMResult:
        """Maximize ``objective``.

        :param objective: maps candidates ``(n, dim)`` to values ``(n,)``, all in one call
        :param init_mean: warm start: the first population is drawn around it, and it is
            itself scored as a member of that population
        :param init_std: spread of the warm start (default ``prior_std``)
        :param transform: applied to every candidate before it is scored and validated
            (e.g. a projection onto a manifold); the distribution is fitted to its output
        :param is_valid: maps candidates ``(n, dim)`` to a boolean mask ``(n,)``, or
            ``(n, blocks)`` judging equal blocks of each candidate (only invalid blocks
            are then redrawn); invalid candidates are redrawn, and those still invalid
            are not scored (the objective only ever sees valid ones), never elites and
            never returned
        :param init_population: the first iteration's candidates ``(n, dim)`` instead of
            draws (e.g. seen states where the space's valid points lie on a thin manifold
            that a Gaussian seldom hits); transformed and validated like draws, never
            redrawn (invalid members are not scored); a warm start replaces its first
        :return: the best candidate found and the optimizer's final state
        :raises RuntimeError: if no valid candidate was found
        :raises FloatingPointError: if the objective returns NaN
        """
        mean = None if init_mean is None else np.asarray(init_mean, float).reshape(self.dim)
        std = (
            self.prior_std
            if init_std is None
            else np.broadcast_to(np.asarray(init_std, float), (self.dim,))
        )
        best, best_value = None, -np.inf
        elite_values = []
        for iteration in range(self.n_iterations):
            if iteration == 0 and init_population is not None:
                candidates, valid = self._given_population(init_population, transform, is_valid)
            else:
                candidates, valid = self._draw_valid(mean, std, transform, is_valid)
            if iteration == 0 and mean is not None:
                start = self._apply(transform, self._clip(mean)[None])
                if is_valid is None or np.all(self._validity(is_valid, start)[0]):
                    candidates[0], valid[0] = start[0], True
            n_valid = int(valid.sum())
            if n_valid == 0:
                continue
            values = np.full(len(candidates), -np.inf)
            scored = candidates if is_valid is None else candidates[valid]
            values[valid] = self._evaluate(objective, scored)
            elites = np.argpartition(-values, min(self.n_elites, n_valid) - 1)
            elites = elites[: min(self.n_elites, n_valid)]
            top = elites[np.argmax(values[elites])]
            if values[top] > best_value:
                best, best_value = candidates[top].copy(), float(values[top])
            elite_values.append(float(values[elites].mean()))
            elite_mean = candidates[elites].mean(axis=0)
            elite_std = candidates[elites].std(axis=0)
            if mean is None:
                mean, std = elite_mean, np.maximum(elite_std, self.min_std)
            else:
                mean = self.smoothing * mean + (1 - self.smoothing) * elite_mean
                std = self.smoothing * std + (1 - self.smoothing) * elite_std
                std = np.maximum(std, self.min_std)
        if best is None:
            raise RuntimeError(
                f"CEM found no valid candidate with a finite score in {self.n_iterations} "
                f"iterations of {self.population_size}; check is_valid, the search bounds "
                "and the objective"
            )
        return CEMResult(best, best_value, mean, std, elite_values)
