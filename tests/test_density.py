"""The learned density of seen states (``SubgoalDensity``, a zuko spline flow) and CEM
planning through its base space (``SubgoalSpace(density=...)``): on a thin ring, whose
hole the flow's draws avoid and a uniform draw over its bounding box does not."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from gymnasium import spaces

from sb3_ptp.planning import (
    FunctionValue,
    GraphStart,
    PaperCEM,
    PlanningWrapper,
    SeenStart,
    StepCEM,
    SubgoalSpace,
)
from sb3_ptp.planning.coordinates import DensityCoordinates, SubgoalCoordinates
from sb3_ptp.planning.density import SubgoalDensity
from sb3_ptp.planning.starts import Start

pytest.importorskip("zuko")

INNER, OUTER = 1.6, 2.0  # the ring's radii
#: the ring's share of its bounding box [-2, 2]^2: pi (2^2 - 1.6^2) / 16
RING_SHARE = np.pi * (OUTER**2 - INNER**2) / (2 * OUTER) ** 2
TINY = dict(transforms=3, hidden=(32, 32))
FIT = dict(max_steps=300, check_every=50)
SMALL_CEM = dict(population_size=200, n_iterations=8)
BOX = spaces.Box(-3.0, 3.0, (2,), np.float64)
OBSERVATION_SPACE = spaces.Dict({"observation": BOX, "achieved_goal": BOX, "desired_goal": BOX})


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
    it 86% of the time (3 times as often), 1% in the hole's inner part (radius < 1.3)."""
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
    report = SubgoalDensity(**TINY).fit(ring, max_steps=60, check_every=20, seed=0)
    assert report.validation_log_prob[-1] > report.validation_log_prob[0]


def test_a_failed_fit_leaves_the_density_as_it_was(ring) -> None:
    """A fit that fails once it has started (here the optimizer refuses a negative step
    size, after the new data's scaling was taken) raises and leaves a fitted density's
    flow and scaling as they were; bad fit settings are refused."""
    density = SubgoalDensity(**TINY)
    density.fit(ring[:300], seed=0, max_steps=20, check_every=10)
    before = density.to_subgoals(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="learning rate"):
        density.fit(ring[300:] * 5.0, seed=1, max_steps=20, check_every=10, learning_rate=-1.0)
    np.testing.assert_array_equal(density.to_subgoals(np.zeros((5, 2))), before)
    for bad in ({"check_every": 0}, {"patience": 0}):
        with pytest.raises(ValueError, match="integer >= 1"):
            density.fit(ring[:300], **bad)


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


# ------------------------------------------------------------------ planning through it
class StillModel:
    """A goal-conditioned model on the 2-D box that never moves (the plans are the test)."""

    observation_space = OBSERVATION_SPACE
    action_space = spaces.Box(-1.0, 1.0, (2,))

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        return np.zeros((len(obs["desired_goal"]), 2)), state


def into_hole(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """How deep each segment ``start -> end`` cuts into the disc of radius ``INNER``."""
    along = end - start
    t = -(start * along).sum(-1) / np.maximum((along * along).sum(-1), 1e-12)
    closest = start + np.clip(t, 0.0, 1.0)[:, None] * along
    return np.maximum(0.0, INNER - np.linalg.norm(closest, axis=-1))


def detour_steps(observation, achieved_goal, desired_goal):
    """Steps along the straight segment, and 40 more per unit it cuts into the hole: the
    fastest way across goes round the hole, the fastest sub-goal lies off the ring."""
    length = np.linalg.norm(desired_goal - achieved_goal, axis=-1)
    return np.maximum(length / 0.25 + 40.0 * into_hole(achieved_goal, desired_goal), 1.0)


def across(start: tuple[float, float], goal: tuple[float, float]) -> dict[str, np.ndarray]:
    start_ = np.asarray(start, float)
    return {"observation": start_, "achieved_goal": start_, "desired_goal": np.asarray(goal)}


def wrapper(planner, density=None, steps_fn=detour_steps, **space) -> PlanningWrapper:
    """The still model planned for on the ring's seen states with ``steps_fn`` as value."""
    value = FunctionValue(lambda *args: -steps_fn(*args[:3]), OBSERVATION_SPACE, steps_fn)
    value.max_horizon = 100
    seen = ring_points(1000, seed=11)
    space = SubgoalSpace(
        seen_states={"observation": seen, "achieved_goal": seen}, density=density, **space
    )
    return PlanningWrapper(StillModel(), planner=planner, space=space, value=value, seed=0)


def first_plan(planner: PlanningWrapper, obs: dict):
    return planner.planner.plan(obs, None, 0, None)


ONE_SUBGOAL = {
    "paper": lambda: PaperCEM(n_segments=2, cem_kwargs=SMALL_CEM),
    "steps": lambda: StepCEM(max_subgoals=1, cem_kwargs=SMALL_CEM),
}


@pytest.mark.parametrize("make", ONE_SUBGOAL.values(), ids=ONE_SUBGOAL.keys())
def test_cem_with_a_density_keeps_its_sub_goal_on_the_ring(density, make) -> None:
    """Across the hole with one sub-goal: CEM over the box puts it off the ring (where both
    segments just miss the hole, radius about 2.9); through the density it stays on the
    ring, the one the density contains (the seen-state check is off, to see the density
    alone)."""
    obs = across((-1.8, 0.0), (1.8, 0.0))
    free = first_plan(wrapper(make(), keep_near_seen=False), obs)
    assert len(free.subgoals) == 1 and not on_ring(free.subgoals, margin=0.3).any()
    planned = wrapper(make(), density, keep_near_seen=False)
    assert isinstance(planned.planner.coordinates(1), DensityCoordinates)
    plan = first_plan(planned, obs)
    assert len(plan.subgoals) == 1
    assert on_ring(plan.subgoals, margin=0.15).all(), np.linalg.norm(plan.subgoals)
    assert density.contains(plan.subgoals).all()
    straight = detour_steps(None, obs["achieved_goal"][None], obs["desired_goal"][None])[0]
    assert plan.objective > -straight  # better than cutting through the hole


def test_the_image_cache_changes_no_plan_and_runs_the_flow_on_each_point_once(
    density, monkeypatch
) -> None:
    """CEM checks, redraws and scores the same base points; with the cache (the default)
    each is mapped once per search, and the plan is that of the plain mapping."""
    calls: list[int] = []
    plain_map = SubgoalDensity.to_subgoals

    def counted(self, base):
        calls.append(len(base))
        return plain_map(self, base)

    monkeypatch.setattr(SubgoalDensity, "to_subgoals", counted)
    plans, mapped = {}, {}
    for cache in (True, False):
        planned = wrapper(StepCEM(max_subgoals=2, cem_kwargs=SMALL_CEM), density)
        coordinates = planned.planner.coordinates(2)
        coordinates.cache = cache
        planned.planner.coordinates(1).cache = cache
        calls.clear()
        plans[cache] = first_plan(planned, across((-1.8, 0.0), (1.8, 0.0)))
        mapped[cache] = sum(calls)
    # the flow runs in float32, whose sums differ in the last bits with the batch's size
    np.testing.assert_allclose(plans[True].subgoals, plans[False].subgoals, atol=1e-4)
    assert plans[True].objective == pytest.approx(plans[False].objective, abs=1e-4)
    assert mapped[True] < 0.6 * mapped[False], mapped


def test_going_straight_stays_among_the_candidates(density) -> None:
    """Where going straight is best, a density changes nothing: the paper's CEM keeps the
    straight line's sub-goals (which lie on the ring here) and CEM over steps plans none."""

    def straight_steps(observation, achieved_goal, desired_goal):
        return np.maximum(np.linalg.norm(desired_goal - achieved_goal, axis=-1) / 0.25, 1.0)

    obs = across((-0.6, 1.8), (0.6, 1.8))
    paper = wrapper(PaperCEM(n_segments=3, cem_kwargs=SMALL_CEM), density, steps_fn=straight_steps)
    plan = first_plan(paper, obs)
    assert "straight line" in plan.reason
    np.testing.assert_allclose(plan.subgoals, [[-0.2, 1.8], [0.2, 1.8]])
    steps = wrapper(StepCEM(cem_kwargs=SMALL_CEM), density, steps_fn=straight_steps)
    plan = first_plan(steps, across((-1.8, 0.0), (1.8, 0.0)))  # straight through the hole
    assert len(plan.subgoals) == 0 and plan.reason.startswith("direct")


@pytest.mark.parametrize(
    "start", [SeenStart, lambda: GraphStart(n_nodes=60)], ids=["seen", "graph"]
)
def test_starts_given_in_sub_goal_space_are_mapped_to_the_base_space(density, start) -> None:
    """Seen states and a graph's path start CEM in the base space (their images are the
    given sub-goals); the plan's sub-goals stay on the ring."""
    planned = wrapper(
        StepCEM(max_subgoals=2, start=start(), cem_kwargs=SMALL_CEM),
        density,
        keep_near_seen=False,
    )
    plan = first_plan(planned, across((-1.8, 0.0), (1.8, 0.0)))
    assert 1 <= len(plan.subgoals) <= 2
    assert density.contains(plan.subgoals).all()
    coordinates = planned.planner.coordinates(2)
    given = ring_points(6, seed=12)
    mean, population = given[:2].reshape(-1), given.reshape(3, 4)
    mapped = coordinates.start(Start(mean=mean, std=0.5, population=population))
    np.testing.assert_allclose(coordinates.to_subgoals(mapped.mean), mean, atol=1e-3)
    np.testing.assert_allclose(coordinates.to_subgoals(mapped.population), population, atol=1e-3)
    np.testing.assert_allclose(mapped.std, 0.5 / np.tile(density.scale, 2))


def test_a_space_fits_its_density_on_the_seen_states_at_bind(ring) -> None:
    """``density="fit"`` (or an unfitted density) is fit at bind on the seen goals, with
    ``density_fit_kwargs``; a density of another size is refused, naming both."""
    fitted = wrapper(
        PaperCEM(n_segments=2, cem_kwargs=SMALL_CEM),
        "fit",
        density_fit_kwargs=dict(max_steps=20, check_every=10),
    )
    assert fitted.space.density.fitted and fitted.space.density.dim == 2
    assert isinstance(fitted.planner.coordinates(1), DensityCoordinates)
    plain = wrapper(PaperCEM(n_segments=2, cem_kwargs=SMALL_CEM))
    assert type(plain.planner.coordinates(1)) is SubgoalCoordinates
    wrong = SubgoalDensity(**TINY)
    wrong.fit(np.random.default_rng(0).normal(size=(50, 3)), max_steps=2)
    with pytest.raises(ValueError, match="models points of 3 dimensions, the goals have 2"):
        wrapper(PaperCEM(), wrong)
    with pytest.raises(ValueError, match="a density or a project, not both"):
        SubgoalSpace(density="fit", project=lambda x: x)
    with pytest.raises(ValueError, match="density must be"):
        SubgoalSpace(density="flow")


def test_a_checkpoint_callback_fits_and_saves_the_density_of_the_buffer(tmp_path) -> None:
    """While a TDM trains, the callback fits a density on its replay buffer's achieved
    goals every ``save_freq`` steps and saves it beside the checkpoints; the saved
    density loads, models the goals' size and puts most of the buffer's goals inside."""
    from stable_baselines3.common.env_util import make_vec_env

    import gym_ptp  # noqa: F401  (registers the envs)
    from sb3_ptp import TDM
    from sb3_ptp.planning import DensityCheckpointCallback, replay_buffer_states

    env = make_vec_env("ptp/PointmassUWall-v0", n_envs=1, seed=0)
    model = TDM("MultiInputPolicy", env, max_tau=5, learning_starts=50, seed=0)
    callback = DensityCheckpointCallback(
        100,
        tmp_path,
        density_kwargs={"transforms": 1, "hidden": (16,)},
        fit_kwargs={"max_steps": 60, "check_every": 20},
    )
    model.learn(200, callback=callback)
    saved = sorted(path.name for path in tmp_path.glob("*.pt"))
    assert saved == ["density_100_steps.pt", "density_200_steps.pt"]
    loaded = SubgoalDensity.load(tmp_path / "density_200_steps.pt")
    goals = replay_buffer_states(model)["achieved_goal"]
    assert loaded.dim == goals.shape[1] == 2
    np.testing.assert_allclose(loaded.log_prob(goals[:50]), callback.density.log_prob(goals[:50]))
    assert loaded.contains(goals).mean() > 0.9
    with pytest.raises(ValueError, match="save_freq"):
        DensityCheckpointCallback(0, tmp_path)
