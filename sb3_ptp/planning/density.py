"""A learned density of the states the agent has seen: a normalizing flow that maps a
standard normal onto them, so that sub-goals can be drawn where the agent has been.

The paper searches a VAE's latent space from its prior and projects every candidate
(decode, then encode; Section 4, the context of Eq. 3); image latents lie on a thin sheet
that such draws seldom hit. Its Section 6 names the remedy as future work: a density
model of reachable states to draw sub-goals from. :class:`SubgoalDensity` is that model.
A planner then searches the flow's base space (:mod:`sb3_ptp.planning.coordinates`):
every candidate is the flow's image of a base point, so each lies where the data did.

The flow comes from `zuko <https://github.com/probabilists/zuko>`_, an optional extra
(``pip install "gym_ptp[flow]"``), imported when a flow is first built.
"""

from __future__ import annotations

import copy
import importlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from sb3_ptp.common.validation import is_whole_number
from sb3_ptp.common.weights import load_weights, read_config, save_weights

#: the install command named when zuko is missing
INSTALL_HINT = 'pip install "gym_ptp[flow]"'
#: the smallest standard deviation a data dimension is scaled by (a constant dimension)
MIN_SCALE = 1e-6
#: share of held-out seen states that :meth:`SubgoalDensity.contains` leaves out: a flow
#: is a bijection of the whole space, so some base points map into holes of the data (the
#: image of a ball is simply connected) or far out; the floor on the log density rejects them
DEFAULT_FLOOR_QUANTILE = 0.01


#: the most distinct points a density of seen states is fit on
MAX_FIT_POINTS = 50_000


def fit_points(
    points: np.ndarray, rng: np.random.Generator, max_points: int = MAX_FIT_POINTS
) -> np.ndarray:
    """The distinct rows of ``points`` ``(n, dim)``, at most ``max_points`` of them drawn
    without replacement: what a density of seen states is fit on (a replay buffer repeats
    the states where episodes rest)."""
    distinct = np.unique(np.asarray(points, float), axis=0)
    if len(distinct) > max_points:
        distinct = distinct[rng.choice(len(distinct), max_points, replace=False)]
    return distinct


def import_zuko() -> Any:
    """The ``zuko`` module, or an ImportError naming the extra that installs it."""
    try:
        return importlib.import_module("zuko")
    except ImportError as error:
        raise ImportError(
            f"SubgoalDensity builds its flow with zuko, which is not installed: {INSTALL_HINT}"
        ) from error


@dataclass
class DensityConfig:
    """Everything needed to rebuild a :class:`SubgoalDensity` (saved next to its weights).

    :param dim: size of the points (None until the first fit)
    :param transforms: number of spline coupling layers
    :param hidden: hidden layer sizes of each layer's conditioner network
    :param bins: spline bins per dimension
    :param floor_quantile: share of the held-out points left below :attr:`log_prob_floor`
        (0: no floor)
    :param mean: the training points' mean (set by :meth:`SubgoalDensity.fit`)
    :param scale: their standard deviation, floored at :data:`MIN_SCALE`
    :param log_prob_floor: the ``floor_quantile`` quantile of the held-out points' log
        density (set by :meth:`SubgoalDensity.fit`; None without a floor)
    """

    dim: int | None = None
    transforms: int = 3
    hidden: tuple[int, ...] = (64, 64)
    bins: int = 8
    floor_quantile: float = DEFAULT_FLOOR_QUANTILE
    mean: list[float] | None = field(default=None)
    scale: list[float] | None = field(default=None)
    log_prob_floor: float | None = None

    def __post_init__(self) -> None:
        self.hidden = tuple(int(size) for size in self.hidden)
        for name in ("transforms", "bins"):
            value = getattr(self, name)
            if not (is_whole_number(value) and value >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {value}")
        if self.dim is not None and not (is_whole_number(self.dim) and self.dim >= 1):
            raise ValueError(f"dim must be an integer >= 1, got {self.dim}")
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden must be one or more sizes >= 1, got {self.hidden}")
        if not 0.0 <= self.floor_quantile < 1.0:
            raise ValueError(f"floor_quantile must be in [0, 1), got {self.floor_quantile}")


@dataclass
class FitReport:
    """How a fit went: the mean validation log-likelihood per point (data units) at each
    check, the steps taken, and whether it stopped on no improvement."""

    validation_log_prob: list[float] = field(default_factory=list)
    steps: int = 0
    best_step: int = 0
    stopped_early: bool = False


class SubgoalDensity:
    """A normalizing flow fit on seen states (goal vectors or VAE latents).

    The flow is zuko's neural spline flow (``zuko.flows.NSF``) with coupling layers
    (``passes=2``). Why: monotonic rational-quadratic splines bend a Gaussian into rings,
    holes and thin sheets in a few layers, where affine layers (MAF, RealNVP) need many
    more; coupling inverts in two passes whatever the dimension, so mapping base points to
    data (what CEM does a thousand times an iteration) costs two network calls, not one
    per dimension as a fully autoregressive flow's would. The splines act on
    ``[-5, 5]`` (identity outside), so the data are standardized first.

    A flow maps the whole base space onto the whole data space, so a search free to go
    anywhere in the base space can still reach points the data never had (into a ring's
    hole, out in the tails): :meth:`contains` says whether a point's log density is above
    that of all but ``floor_quantile`` of the held-out points, and a sub-goal space with
    a density rejects sub-goals it does not contain.

    :param dim: size of the points (default: that of the first points fit)
    :param transforms: number of coupling layers
    :param hidden: hidden sizes of each layer's conditioner network
    :param bins: spline bins per dimension
    :param floor_quantile: share of held-out points :meth:`contains` leaves out (0: it
        contains every point)
    """

    def __init__(
        self,
        dim: int | None = None,
        transforms: int = 3,
        hidden: tuple[int, ...] = (64, 64),
        bins: int = 8,
        floor_quantile: float = DEFAULT_FLOOR_QUANTILE,
    ) -> None:
        self.config = DensityConfig(
            dim=dim, transforms=transforms, hidden=hidden, bins=bins, floor_quantile=floor_quantile
        )
        self.flow: th.nn.Module | None = None

    # ------------------------------------------------------------------ the flow
    @property
    def dim(self) -> int | None:
        return self.config.dim

    @property
    def fitted(self) -> bool:
        """Whether the density has a trained flow (:meth:`fit` or :meth:`load`)."""
        return self.flow is not None and self.config.mean is not None

    def _build(self) -> th.nn.Module:
        zuko = import_zuko()
        config = self.config
        return zuko.flows.NSF(
            features=config.dim,
            transforms=config.transforms,
            bins=config.bins,
            passes=2,
            hidden_features=config.hidden,
        )

    def _checked(self, points: np.ndarray | th.Tensor, what: str) -> np.ndarray:
        """``points`` as float64 ``(..., dim)``, refused unless finite and of this size."""
        points = np.asarray(points, dtype=np.float64)
        dim = self.config.dim
        if points.ndim < 1 or (dim is not None and points.shape[-1] != dim):
            got = f"{points.shape[-1]} dimensions" if points.ndim else "a scalar"
            raise ValueError(
                f"this density models points of {dim} dimensions, got {what} of {got} "
                f"(shape {points.shape}): give points (n, {dim}), or fit a SubgoalDensity on "
                "points of the size you plan over (the policy's goals)"
            )
        if not np.isfinite(points).all():
            bad = int((~np.isfinite(points)).any(axis=-1).sum())
            raise ValueError(f"{what} contain NaN or inf ({bad} of them): a broken encoder?")
        return points

    def _require_fitted(self) -> th.nn.Module:
        if not self.fitted:
            raise RuntimeError("the density is not fitted yet: call fit(points) or load(path)")
        return self.flow

    def _standardize(self, points: np.ndarray) -> th.Tensor:
        mean, scale = np.asarray(self.config.mean), np.asarray(self.config.scale)
        return th.as_tensor((points - mean) / scale, dtype=th.float32)

    def _unstandardize(self, points: th.Tensor) -> np.ndarray:
        mean, scale = np.asarray(self.config.mean), np.asarray(self.config.scale)
        return points.double().numpy() * scale + mean

    # ------------------------------------------------------------------ fitting
    def fit(
        self,
        points: np.ndarray,
        max_steps: int = 2000,
        batch_size: int = 256,
        learning_rate: float = 1e-3,
        validation_fraction: float = 0.1,
        check_every: int = 50,
        patience: int = 5,
        seed: int = 0,
    ) -> FitReport:
        """Fit a fresh flow to ``points`` ``(n, dim)`` by maximum likelihood (Adam), keeping
        the weights of the best validation log-likelihood.

        Deterministic given ``seed`` (the split, the batches and the initial weights).

        :param max_steps: the step budget
        :param batch_size: points per step
        :param learning_rate: Adam's step size
        :param validation_fraction: share of the points held out (at least one point)
        :param check_every: steps between two validation checks
        :param patience: checks without improvement before stopping
        :param seed: seed of the split, the batches and the initial weights
        :raises ValueError: for points of another size, NaN or inf, or too few points
        """
        points = self._checked(points, "the points to fit")
        if points.ndim != 2 or len(points) < 2:
            raise ValueError(f"fit needs points of shape (n >= 2, dim), got {points.shape}")
        counts = dict(
            max_steps=max_steps, batch_size=batch_size, check_every=check_every, patience=patience
        )
        for name, value in counts.items():
            if not (is_whole_number(value) and value >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {value}")
        if not 0.0 < validation_fraction < 1.0:
            raise ValueError(f"validation_fraction must be in (0, 1), got {validation_fraction}")
        previous = copy.deepcopy(self.config)
        try:
            return self._fit(
                points,
                max_steps,
                batch_size,
                learning_rate,
                validation_fraction,
                check_every,
                patience,
                seed,
            )
        except BaseException:
            self.config = previous  # a failed fit leaves the density as it was
            raise

    def _fit(
        self,
        points: np.ndarray,
        max_steps: int,
        batch_size: int,
        learning_rate: float,
        validation_fraction: float,
        check_every: int,
        patience: int,
        seed: int,
    ) -> FitReport:
        self.config.dim = points.shape[1]
        rng = np.random.default_rng(seed)
        order = rng.permutation(len(points))
        n_validation = min(len(points) - 1, max(1, round(validation_fraction * len(points))))
        validation, train = points[order[:n_validation]], points[order[n_validation:]]
        mean, scale = train.mean(axis=0), np.maximum(train.std(axis=0), MIN_SCALE)
        self.config.mean, self.config.scale = mean.tolist(), scale.tolist()
        with th.random.fork_rng(devices=[]):
            th.manual_seed(seed)
            flow = self._build()
        train_x, validation_x = self._standardize(train), self._standardize(validation)
        # the log-likelihood of the data, not of their standardized copies
        log_scale = float(np.log(scale).sum())
        optimizer = th.optim.Adam(flow.parameters(), lr=learning_rate)
        report, best_state, best, waited = FitReport(), None, -math.inf, 0
        for step in range(1, max_steps + 1):
            flow.train()
            batch = train_x[rng.integers(len(train_x), size=min(batch_size, len(train_x)))]
            loss = -flow().log_prob(batch).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            if step % check_every and step != max_steps:
                continue
            flow.eval()
            with th.no_grad():
                value = float(flow().log_prob(validation_x).mean()) - log_scale
            report.validation_log_prob.append(value)
            report.steps = step
            if value > best:  # NaN never is
                best, waited, report.best_step = value, 0, step
                best_state = copy.deepcopy(flow.state_dict())
            else:
                waited += 1
                if waited >= patience:
                    report.stopped_early = step < max_steps
                    break
        if best_state is None:
            raise FloatingPointError(
                "the flow's validation log-likelihood was never finite: lower learning_rate?"
            )
        flow.load_state_dict(best_state)
        flow.eval()
        self.flow = flow
        self.config.log_prob_floor = None
        if self.config.floor_quantile > 0:
            held_out = self.log_prob(validation)
            self.config.log_prob_floor = float(np.quantile(held_out, self.config.floor_quantile))
        return report

    # ------------------------------------------------------------------ mapping
    @th.no_grad()
    def to_subgoals(self, base: np.ndarray) -> np.ndarray:
        """The flow's images of base points ``(..., dim)`` (standard normal space) in the
        data's space, same shape."""
        flow = self._require_fitted()
        base = self._checked(base, "the base points")
        z = th.as_tensor(base.reshape(-1, base.shape[-1]), dtype=th.float32)
        return self._unstandardize(flow().transform.inv(z)).reshape(base.shape)

    @th.no_grad()
    def to_base(self, points: np.ndarray) -> np.ndarray:
        """The base points ``(..., dim)`` whose images are ``points`` (the inverse of
        :meth:`to_subgoals`)."""
        flow = self._require_fitted()
        points = self._checked(points, "the points")
        x = self._standardize(points.reshape(-1, points.shape[-1]))
        return flow().transform(x).double().numpy().reshape(points.shape)

    @th.no_grad()
    def log_prob(self, points: np.ndarray) -> np.ndarray:
        """Log density of ``points`` ``(..., dim)`` in the data's units, shape ``(...)``."""
        flow = self._require_fitted()
        points = self._checked(points, "the points")
        x = self._standardize(points.reshape(-1, points.shape[-1]))
        log_scale = float(np.log(self.config.scale).sum())
        values = flow().log_prob(x).double().numpy() - log_scale
        return values.reshape(points.shape[:-1])

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether each of ``points`` ``(..., dim)`` lies where the seen states do: its log
        density is at least :attr:`DensityConfig.log_prob_floor` (all True without a
        floor); shape ``(...)``."""
        floor = self.config.log_prob_floor
        if floor is None:
            self._require_fitted()
            return np.ones(self._checked(points, "the points").shape[:-1], dtype=bool)
        return self.log_prob(points) >= floor

    def sample(self, n: int, seed: int | None = None) -> np.ndarray:
        """``n`` draws ``(n, dim)`` from the density: images of standard normal draws."""
        self._require_fitted()
        base = np.random.default_rng(seed).standard_normal((n, self.config.dim))
        return self.to_subgoals(base)

    @property
    def scale(self) -> np.ndarray:
        """The data's standard deviation per dimension: how a spread given in data units
        is read in base units (roughly: the flow is fit on standardized data)."""
        self._require_fitted()
        return np.asarray(self.config.scale)

    # ------------------------------------------------------------------ save / load
    def save(self, path: str | Path) -> Path:
        """Write ``<path>.pt`` (state dict) and ``<path>.json`` (config); returns the .pt."""
        return save_weights(self._require_fitted(), self.config, path)

    @classmethod
    def load(cls, path: str | Path) -> SubgoalDensity:
        """Rebuild a saved density (``torch.load(weights_only=True)``, config from JSON).

        :raises ValueError: if the config or weights are missing, unreadable, or do not
            match each other
        """
        config = read_config(path, DensityConfig, "density")
        if config.dim is None or config.mean is None or config.scale is None:
            raise ValueError(
                f"the density config {Path(path).with_suffix('.json')} is not of a fitted density"
            )
        density = cls()
        density.config = config
        density.flow = load_weights(density._build(), path, "density")
        return density
