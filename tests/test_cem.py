"""The generic cross-entropy method: optima of known functions, options and bad input."""

import numpy as np
import pytest

from sb3_ptp.planning.cem import CEM

CENTRE = np.array([1.5, -2.0, 0.5])


def quadratic(x: np.ndarray) -> np.ndarray:
    return -((x - CENTRE) ** 2).sum(axis=1)


def narrow_peak(x: np.ndarray) -> np.ndarray:
    """A peak 0.1 wide on a broad bump 2.8 wide, both at ``CENTRE[:2]``."""
    r2 = ((x - CENTRE[:2]) ** 2).sum(axis=1)
    return np.exp(-r2 / 0.02) + 0.1 * np.exp(-r2 / 8.0)


def test_quadratic_with_bounds() -> None:
    result = CEM(3, low=-5.0, high=5.0, seed=0).optimize(quadratic)
    np.testing.assert_allclose(result.solution, CENTRE, atol=0.05)
    assert result.value == pytest.approx(quadratic(result.solution[None])[0])
    assert result.value > -1e-2
    assert len(result.elite_values) == 15
    assert result.elite_values[-1] >= result.elite_values[0]


def test_quadratic_with_gaussian_prior() -> None:
    result = CEM(3, prior_std=3.0, seed=1).optimize(quadratic)
    np.testing.assert_allclose(result.solution, CENTRE, atol=0.05)


def test_narrow_peak() -> None:
    result = CEM(2, low=-5.0, high=5.0, seed=2).optimize(narrow_peak)
    np.testing.assert_allclose(result.solution, CENTRE[:2], atol=0.05)
    assert result.value > 0.9


def test_bounds_are_respected() -> None:
    result = CEM(3, low=-1.0, high=1.0, seed=0).optimize(quadratic)
    np.testing.assert_allclose(result.solution, np.clip(CENTRE, -1, 1), atol=0.05)
    assert (np.abs(result.solution) <= 1.0).all()


def test_seed_reproducible() -> None:
    first = CEM(3, low=-5, high=5, seed=7, n_iterations=3).optimize(quadratic)
    second = CEM(3, low=-5, high=5, seed=7, n_iterations=3).optimize(quadratic)
    np.testing.assert_array_equal(first.solution, second.solution)


def test_warm_start_is_scored() -> None:
    cem = CEM(3, low=-5.0, high=5.0, population_size=10, n_iterations=1, seed=0)
    result = cem.optimize(quadratic, init_mean=CENTRE, init_std=2.0)
    np.testing.assert_array_equal(result.solution, CENTRE)


def test_one_forward_pass_per_iteration() -> None:
    calls = []

    def objective(x: np.ndarray) -> np.ndarray:
        calls.append(len(x))
        return quadratic(x)

    CEM(3, population_size=300, n_iterations=4, low=-5, high=5, seed=0).optimize(objective)
    assert calls == [300] * 4


def test_validity_rejection() -> None:
    """Maximize x0 where only x0 < 0 is valid: nothing invalid is ever returned."""

    def is_valid(x: np.ndarray) -> np.ndarray:
        return x[:, 0] < 0.0

    def objective(x: np.ndarray) -> np.ndarray:
        assert is_valid(x).all(), "the objective was given an invalid candidate"
        return x[:, 0]

    for seed in range(5):
        result = CEM(2, low=-5, high=5, seed=seed).optimize(objective, is_valid=is_valid)
        assert result.solution[0] < 0.0
        assert result.solution[0] > -0.1


def test_block_validity_redraws_only_invalid_blocks() -> None:
    """Ten blocks, each valid half of the time: whole candidates are all valid once in
    1024 draws, but redrawing only the invalid blocks makes nearly every one valid."""
    seen: list[np.ndarray] = []

    def objective(x: np.ndarray) -> np.ndarray:
        seen.append(x)
        return -np.square(x - 0.5).sum(axis=1)

    def blocks_positive(x: np.ndarray) -> np.ndarray:
        return x.reshape(len(x), 10, 2)[:, :, 0] > 0

    cem = CEM(20, population_size=100, n_iterations=3, low=-1, high=1, seed=0)
    result = cem.optimize(objective, is_valid=blocks_positive)
    scored = np.concatenate(seen)
    assert blocks_positive(scored).all()
    assert len(seen[0]) >= 95  # almost the whole first population became valid
    assert blocks_positive(result.solution[None]).all()
    with pytest.raises(ValueError, match="blocks dividing"):
        CEM(20, population_size=10, n_iterations=1).optimize(
            objective, is_valid=lambda x: np.ones((len(x), 3), dtype=bool)
        )


def test_no_valid_candidate_raises() -> None:
    cem = CEM(2, low=-1, high=1, population_size=20, n_iterations=2, max_resample_rounds=1)
    with pytest.raises(RuntimeError, match="no valid candidate"):
        cem.optimize(narrow_peak, is_valid=lambda x: np.zeros(len(x), bool))


def test_transform_is_applied_before_scoring() -> None:
    seen = []

    def objective(x: np.ndarray) -> np.ndarray:
        seen.append(x.copy())
        return quadratic(x)

    def to_grid(x: np.ndarray) -> np.ndarray:
        return np.round(x * 4) / 4

    result = CEM(3, low=-5, high=5, seed=0, n_iterations=5).optimize(objective, transform=to_grid)
    assert all(np.array_equal(x, to_grid(x)) for x in seen)
    np.testing.assert_array_equal(result.solution, CENTRE)


def collapsing_projection(x: np.ndarray) -> np.ndarray:
    """Onto the unit circle of the first two of 6 dimensions where a point lies within
    0.3 of it, else onto one fixed point of it (as a VAE's decode-then-encode does far
    from its data)."""
    radius = np.linalg.norm(x[:, :2], axis=1)
    off_plane = np.linalg.norm(x[:, 2:], axis=1)
    near = np.hypot(radius - 1.0, off_plane) < 0.3
    angle = np.where(near, np.arctan2(x[:, 1], x[:, 0]), 0.0)
    out = np.zeros_like(x)
    out[:, 0], out[:, 1] = np.cos(angle), np.sin(angle)
    return out


def test_a_first_population_of_seen_points_finds_a_peak_on_a_thin_manifold() -> None:
    peak = np.array([np.cos(2.0), np.sin(2.0), 0, 0, 0, 0])

    def objective(x: np.ndarray) -> np.ndarray:
        return -np.linalg.norm(x - peak, axis=1)

    angles = np.random.default_rng(1).uniform(-np.pi, np.pi, 50)
    seen = np.zeros((50, 6))
    seen[:, 0], seen[:, 1] = np.cos(angles), np.sin(angles)
    population = seen[np.random.default_rng(2).integers(50, size=100)]
    kwargs = dict(population_size=100, n_iterations=6, prior_std=1.0, seed=0)
    from_prior = CEM(6, **kwargs).optimize(objective, transform=collapsing_projection)
    from_seen = CEM(6, **kwargs).optimize(
        objective, transform=collapsing_projection, init_population=population
    )
    assert from_prior.value < -1.0  # the prior's draws all collapse far from the peak
    assert from_seen.value > -0.1
    assert from_seen.value >= objective(collapsing_projection(population)).max()


def test_first_population_is_scored_as_given_with_the_warm_start_first() -> None:
    scored = []

    def objective(x: np.ndarray) -> np.ndarray:
        scored.append(x.copy())
        return quadratic(x)

    population = np.random.default_rng(0).normal(size=(20, 3))
    given = population.copy()
    CEM(3, population_size=20, n_iterations=2, seed=0).optimize(
        objective, init_mean=np.ones(3), init_population=population
    )
    np.testing.assert_array_equal(population, given)  # not written into
    np.testing.assert_array_equal(scored[0][0], np.ones(3))
    np.testing.assert_array_equal(scored[0][1:], given[1:])
    with pytest.raises(ValueError, match=r"init_population must have shape \(n >= 1, 3\)"):
        CEM(3).optimize(quadratic, init_population=np.zeros((5, 2)))


def test_nan_objective_raises() -> None:
    with pytest.raises(FloatingPointError, match="NaN"):
        CEM(2, low=-1, high=1).optimize(lambda x: np.full(len(x), np.nan))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(dim=0), "dim"),
        (dict(dim=2, population_size=1), "population_size"),
        (dict(dim=2, n_iterations=0), "n_iterations"),
        (dict(dim=2, elite_fraction=0.0), "elite_fraction"),
        (dict(dim=2, smoothing=1.0), "smoothing"),
        (dict(dim=2, low=0.0), "both low and high"),
        (dict(dim=2, low=1.0, high=0.0), "lower bound"),
        (dict(dim=2, low=-np.inf, high=np.inf), "finite"),
    ],
)
def test_bad_parameters(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CEM(**kwargs)


def test_bad_objective_shape() -> None:
    with pytest.raises(ValueError, match="objective must return shape"):
        CEM(2, low=-1, high=1).optimize(lambda x: x)
