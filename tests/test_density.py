"""The learned density of seen states (``SubgoalDensity``, a zuko spline flow), on a thin
ring, whose hole the flow's draws avoid and a uniform draw over its bounding box does
not."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from sb3_ptp.planning.density import SubgoalDensity

pytest.importorskip("zuko")

INNER, OUTER = 1.6, 2.0  # the ring's radii
#: the ring's share of its bounding box [-2, 2]^2: pi (2^2 - 1.6^2) / 16
RING_SHARE = np.pi * (OUTER**2 - INNER**2) / (2 * OUTER) ** 2
TINY = dict(transforms=3, hidden=(32, 32))
FIT = dict(max_steps=300, check_every=50)


def ring_points(n: int, seed: int) -> np.ndarray:
    """``n`` points uniform over the ring ``INNER <= r <= OUTER``."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0.0, 2.0 * np.pi, n)
    radius = np.sqrt(rng.uniform(INNER**2, OUTER**2, n))
    return np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)


def on_ring(points: np.ndarray, margin: float = 0.0) -> np.ndarray:
    radius = np.linalg.norm(points, axis=-1)
    return (radius >= INNER - margin) & (radius <= OUTER + margin)


@pytest.fixture(scope="module")
def ring() -> np.ndarray:
    return ring_points(2000, seed=0)


@pytest.fixture(scope="module")
def density(ring: np.ndarray) -> SubgoalDensity:
    density = SubgoalDensity(**TINY)
    density.fit(ring, seed=0, **FIT)
    return density


# ------------------------------------------------------------------ the density itself
def test_flow_draws_land_on_the_ring_far_more_often_than_uniform_draws(density) -> None:
    """The ring covers 28% of its bounding box; the flow's images of N(0, I) draws lie on
    it about 90% of the time (3 times as often), in its hole under 3%."""
    rng = np.random.default_rng(1)
    drawn = density.to_subgoals(rng.standard_normal((4000, 2)))
    uniform = rng.uniform(-OUTER, OUTER, (4000, 2))
    flow_share, uniform_share = on_ring(drawn).mean(), on_ring(uniform).mean()
    assert uniform_share == pytest.approx(RING_SHARE, abs=0.03)
    assert flow_share >= 0.8, flow_share
    assert flow_share >= 2.5 * uniform_share, (flow_share, uniform_share)
    in_hole = np.linalg.norm(drawn, axis=1) < INNER - 0.3
    assert in_hole.mean() < 0.05, in_hole.mean()
    assert on_ring(density.sample(2000, seed=2)).mean() >= 0.8


def test_to_base_inverts_to_subgoals(density) -> None:
    base = np.random.default_rng(3).standard_normal((500, 2))
    np.testing.assert_allclose(density.to_base(density.to_subgoals(base)), base, atol=1e-3)
    points = ring_points(100, seed=4)
    np.testing.assert_allclose(density.to_subgoals(density.to_base(points)), points, atol=1e-3)
    batch = base.reshape(5, 100, 2)  # any leading shape
    assert density.to_subgoals(batch).shape == (5, 100, 2)


def test_the_ring_is_contained_and_its_hole_is_not(density) -> None:
    """The log-density floor (1% of held-out points below it) keeps about 99% of new ring
    points and rejects the hole's middle and the far outside."""
    inside = density.contains(ring_points(2000, seed=5))
    assert inside.mean() >= 0.95, inside.mean()
    hole = np.random.default_rng(6).uniform(-0.6, 0.6, (500, 2))
    far = np.array([[0.0, 3.0], [-2.9, 0.0], [2.5, 2.5]])
    assert not density.contains(hole).any()
    assert not density.contains(far).any()
    assert density.log_prob(hole).max() < density.log_prob(ring_points(500, seed=7)).min() + 5


def test_fit_is_deterministic_given_its_seed(ring) -> None:
    def fitted(seed: int) -> SubgoalDensity:
        density = SubgoalDensity(**TINY)
        density.fit(ring, max_steps=30, check_every=10, seed=seed)
        return density

    base = np.random.default_rng(8).standard_normal((50, 2))
    first, again, other = fitted(0), fitted(0), fitted(1)
    np.testing.assert_array_equal(first.to_subgoals(base), again.to_subgoals(base))
    assert not np.allclose(first.to_subgoals(base), other.to_subgoals(base))


def test_fit_stops_when_the_validation_likelihood_stops_improving(ring) -> None:
    """Without learning (rate 0) the first check stays the best: the fit stops after
    ``patience`` more checks, with those weights."""
    density = SubgoalDensity(**TINY)
    report = density.fit(ring, max_steps=1000, learning_rate=0.0, check_every=5, patience=3)
    assert report.stopped_early
    assert report.steps == 20 and report.best_step == 5
    assert len(report.validation_log_prob) == 4
    learnt = SubgoalDensity(**TINY)
    report = learnt.fit(ring, seed=0, **FIT)
    assert report.validation_log_prob[-1] > report.validation_log_prob[0]


def test_save_and_load_give_identical_outputs(density, tmp_path) -> None:
    path = density.save(tmp_path / "flow")
    assert path.suffix == ".pt" and path.with_suffix(".json").exists()
    loaded = SubgoalDensity.load(tmp_path / "flow")
    base = np.random.default_rng(9).standard_normal((200, 2))
    points = ring_points(200, seed=10)
    np.testing.assert_array_equal(loaded.to_subgoals(base), density.to_subgoals(base))
    np.testing.assert_array_equal(loaded.log_prob(points), density.log_prob(points))
    np.testing.assert_array_equal(loaded.contains(points), density.contains(points))
    np.testing.assert_array_equal(loaded.sample(10, seed=0), density.sample(10, seed=0))


def test_load_refuses_weights_that_do_not_match_the_config(density, tmp_path) -> None:
    path = density.save(tmp_path / "flow")
    config = path.with_suffix(".json")
    config.write_text(config.read_text().replace('"bins": 8', '"bins": 4'))
    with pytest.raises(ValueError, match="do not match its config"):
        SubgoalDensity.load(path)
    config.write_text("{not json")
    with pytest.raises(ValueError, match="cannot read the density config"):
        SubgoalDensity.load(path)


def test_points_of_another_size_and_nan_are_refused(density) -> None:
    with pytest.raises(ValueError, match=r"models points of 2 dimensions, got .* of 3 dimensions"):
        density.to_subgoals(np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"of 2 dimensions, got .* of 5 dimensions"):
        density.log_prob(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        density.to_base(np.array([[0.0, np.nan]]))
    unfitted = SubgoalDensity(dim=2)
    with pytest.raises(ValueError, match="models points of 2 dimensions, got .* of 3"):
        unfitted.fit(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="NaN"):
        SubgoalDensity().fit(np.array([[0.0, 1.0], [np.nan, 2.0], [1.0, 1.0]]))
    with pytest.raises(RuntimeError, match="not fitted"):
        SubgoalDensity().to_subgoals(np.zeros((1, 2)))


def test_without_zuko_the_error_names_the_extra(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "zuko", None)  # import zuko now raises ImportError
    with pytest.raises(ImportError, match=r'pip install "gym_ptp\[flow\]"'):
        SubgoalDensity().fit(ring_points(20, seed=0), max_steps=1)
