"""PlanningWrapper with the step-count planners (``StepCEM``, ``GraphPlanner``): value
adapters' step counts, plans of 0 .. max_subgoals sub-goals with the direct plan always a
candidate, the graph start, the sub-goal follower (switching at reached sub-goals,
budgets, the stopped rule and the lead), the failure memory, the seen-state support, the
defaults on trained SB3 and TDM models, and bad input."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from planning_helpers import GreedyController
from stable_baselines3 import DDPG, SAC, TD3
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.her import HerReplayBuffer

from gym_ptp import geometry
from gym_ptp.envs.pointmass import SUCCESS_DISTANCE
from sb3_ptp.planning import (
    EpisodeState,
    FailureMemory,
    Failures,
    FunctionValue,
    GraphPlanner,
    GraphStart,
    HerValue,
    PaperCEM,
    PlanningWrapper,
    ScheduleFollower,
    SeenStates,
    StepCEM,
    SubgoalFollower,
    SubgoalSpace,
    TDMValue,
    calibrated_tolerances,
    plan_steps,
    repeats_failure,
    sparse_reward_steps,
    tdm_steps,
)
from sb3_ptp.planning.failures import FAILED_REGION_FRACTION
from sb3_ptp.planning.follow import LEAD_FACTOR, STUCK_FRACTION
from sb3_ptp.planning.problem import SEGMENT_STEPS_WITHOUT_HORIZON
from sb3_ptp.planning.starts import seen_spacing
from sb3_ptp.planning.support import CELL_INDEX_MAX_DIM
from sb3_ptp.tdm import TDM

TEST_ID = "ptp/PointmassUWall-Test-v0"
TRAIN_ID = "ptp/PointmassUWall-v0"
SMALL_CEM = dict(population_size=100, n_iterations=4)
SMALL_NET = dict(net_arch=[32, 32])


def small_tdm(env, **kwargs) -> TDM:
    """A TDM with small networks and buffer (a fresh policy_kwargs each: SB3 writes to it)."""
    return TDM("MultiInputPolicy", env, policy_kwargs=dict(SMALL_NET), buffer_size=1000, **kwargs)


def straight_line_steps(observation, achieved_goal, desired_goal):
    """The greedy controller's steps from the shortest-path oracle: at full speed along a
    free straight line; where a wall is in the way (which the controller cannot get round
    on its own), the geodesic plus twice the detour plus a fixed 40 steps, so a chain of
    free segments is the fastest plan; ``inf`` for points inside walls."""
    steps = np.full(len(achieved_goal), np.inf)
    valid = geometry.is_valid_state(achieved_goal) & geometry.is_valid_state(desired_goal)
    start, goal = achieved_goal[valid], desired_goal[valid]
    distance = geometry.geodesic_distance(start, goal)
    detour = distance - np.linalg.norm(start - goal, axis=-1)
    blocked = ~geometry.segments_free(start, goal)
    steps[valid] = np.maximum((distance + 2.0 * detour) / geometry.MAX_STEP + 40.0 * blocked, 1.0)
    return steps


def straight(observation, achieved_goal, desired_goal):
    """Steps at full speed along the straight line (at least one)."""
    return np.maximum(
        np.linalg.norm(desired_goal - achieved_goal, axis=-1) / geometry.MAX_STEP, 1.0
    )


def steps_value(env: gym.Env, steps_fn, max_horizon: int | None = None) -> FunctionValue:
    """Minus ``steps_fn`` as the value, with ``steps_fn`` as its step counts.

    :param max_horizon: the longest segment the value is trusted for
        (``PlanningProblem.max_segment_steps``; None: ``SEGMENT_STEPS_WITHOUT_HORIZON``)
    """
    value = FunctionValue(
        lambda *args: -steps_fn(*args[:3]), env.observation_space, steps_fn=steps_fn
    )
    value.max_horizon = max_horizon
    return value


def oracle_steps_value(env: gym.Env, max_horizon: int | None = None) -> FunctionValue:
    return steps_value(env, straight_line_steps, max_horizon)


def oracle_planner(
    env: gym.Env,
    seen: dict,
    planner="cem",
    *,
    cem: dict | None = None,
    max_horizon: int | None = None,
    is_valid=None,
    follower=None,
    failures=True,
    seed: int | None = None,
    **planner_kwargs,
) -> PlanningWrapper:
    """The greedy controller planned for with the oracle's step counts.

    :param planner: a preset name, made with ``planner_kwargs`` and ``cem`` (its CEM
        settings), or a :class:`Planner`
    """
    if isinstance(planner, str):
        planner = {"name": planner, **planner_kwargs}
        if cem is not None:
            planner["cem_kwargs"] = cem
    return PlanningWrapper(
        GreedyController(env),
        planner=planner,
        space=SubgoalSpace(seen_states=seen, is_valid=is_valid),
        follower=follower,
        value=oracle_steps_value(env, max_horizon),
        failures=failures,
        seed=seed,
    )


def first_plan(wrapper: PlanningWrapper, obs: dict, failures: Failures | None = None):
    """The plan a new episode starts with from ``obs``, given the ``failures`` so far."""
    return wrapper.planner.plan(obs, None, 0, failures)


def failures_of(*segments) -> Failures:
    """A failure record of ``(where, subgoal)`` segments at the default repeat radius."""
    failures = Failures()
    for where, subgoal in segments:
        failures.add(where, subgoal)
    return failures


def follow(wrapper: PlanningWrapper, state: EpisodeState, observation: dict, planned: bool):
    """The follower's target for one env at one step (replanning through the wrapper)."""
    return wrapper.follower.step(
        state, observation, lambda passed: wrapper.replan(state, observation, passed), planned
    )[0]


@pytest.fixture(scope="module")
def test_env():
    env = gym.make(TEST_ID)
    yield env
    env.close()


@pytest.fixture(scope="module")
def seen():
    rng = np.random.default_rng(0)
    positions = geometry.sample_valid_states(rng, 3000).astype(np.float32)
    return {"observation": positions, "achieved_goal": positions}


# ----------------------------------------------------------------------- step counts
@pytest.mark.parametrize("gamma", [0.9, 0.99])
def test_sparse_reward_steps_invert_the_geometric_series(gamma: float) -> None:
    steps = np.arange(1, 60)
    # d steps to the goal: d - 1 rewards of -1, then 0 forever.
    q_values = -np.array([sum(gamma**t for t in range(d - 1)) for d in steps])
    np.testing.assert_allclose(sparse_reward_steps(q_values, gamma), steps, rtol=1e-9)
    assert sparse_reward_steps(np.array([0.5]), gamma)[0] == 1.0
    assert np.isinf(sparse_reward_steps(np.array([-1.0 / (1.0 - gamma)]), gamma)[0])


@pytest.mark.parametrize("gamma", [0.0, 1.0, 1.5])
def test_sparse_reward_steps_refuse_an_undefined_discount(gamma: float) -> None:
    with pytest.raises(ValueError, match="gamma"):
        sparse_reward_steps(np.array([-1.0]), gamma)


def test_tdm_steps_from_the_oracle() -> None:
    """A TDM value of the TDM form, -max(0, D - 0.25 h) for the exact geodesic D, on every
    integer horizon gives the oracle's steps (whole steps: ``ceil(D / 0.25)``) within H,
    and more than H beyond it."""
    rng = np.random.default_rng(1)
    starts = geometry.sample_valid_states(rng, 200)
    goals = geometry.sample_valid_states(rng, 200)
    distance = geometry.geodesic_distance(starts, goals)
    horizons = np.arange(1, 27)
    values = -np.maximum(0.0, distance[:, None] - geometry.MAX_STEP * horizons[None, :])
    steps = tdm_steps(horizons, values, -distance, tolerance=1e-6, reach=1e-3)
    oracle = distance / geometry.MAX_STEP
    within = oracle <= 26
    expected = np.maximum(np.ceil(oracle[within] - 1e-9), 1.0)
    np.testing.assert_allclose(steps[within], expected, atol=1e-2)
    assert (steps[~within] > 26).all()
    # Farther goals beyond H need more steps.
    far = np.flatnonzero(~within)
    order = np.argsort(distance[far])
    assert (np.diff(steps[far][order]) >= -1e-9).all()


def test_tdm_adapter_steps_on_a_coarse_grid(seen) -> None:
    """The adapter's step counts on a grid of 3 horizons, once its tolerances are set (by
    calibration on the seen states; before that it refuses)."""
    model = TDM(
        "MultiInputPolicy", gym.make(TRAIN_ID), policy_kwargs=dict(SMALL_NET), buffer_size=1000
    )
    adapter = TDMValue(model, n_horizons=3)
    assert adapter.horizons.tolist() == [9, 17, 26]
    points = seen["achieved_goal"][:10]
    with pytest.raises(RuntimeError, match="tolerances are not set"):
        adapter.steps(points, points, points[::-1])
    adapter.calibrate(seen)
    assert adapter.tolerance is not None and adapter.reach is not None
    steps = adapter.steps(points, points, points[::-1])
    assert steps.shape == (10,) and (steps >= 1).all() and np.isfinite(steps).all()
    for bad in (1, float("nan"), "8"):
        with pytest.raises(ValueError, match="n_horizons"):
            TDMValue(model, n_horizons=bad)
    with pytest.raises(ValueError, match="reach"):
        TDMValue(model, reach=0.0)


def small_her(algo, reward_type: str, wrapper_class=None):
    """A small untrained ``algo`` with HER on the pointmass of ``reward_type``."""
    env = make_vec_env(
        TRAIN_ID, n_envs=1, env_kwargs=dict(reward_type=reward_type), wrapper_class=wrapper_class
    )
    return algo(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        policy_kwargs=dict(SMALL_NET),
        learning_starts=100,
        seed=0,
    )


@pytest.mark.parametrize("algo", [TD3, SAC])
def test_her_adapter_counts_steps_only_for_a_sparse_reward(algo) -> None:
    def build(reward_type: str):
        return small_her(algo, reward_type)

    sparse = HerValue(build("sparse"))
    assert sparse.reward == "sparse" and sparse.steps_unavailable is None
    assert sparse.success_radius == pytest.approx(SUCCESS_DISTANCE)  # probed from the env
    points = np.zeros((4, 2), dtype=np.float32)
    q_values = sparse.values(points, points, points + 1.0, 1)
    np.testing.assert_allclose(
        sparse.steps(points, points, points + 1.0), sparse_reward_steps(q_values, sparse.gamma)
    )
    dense_model = build("dense")
    assert "sparse" in HerValue(dense_model).steps_unavailable
    assert HerValue(dense_model).success_radius is None

    with pytest.raises(ValueError, match="reward is dense"):  # a step planner refuses it
        PlanningWrapper(dense_model, planner=StepCEM())
    with pytest.raises(NotImplementedError, match="reward is dense"):
        HerValue(dense_model).steps(points, points, points)
    # Told that the reward is sparse, the adapter believes it; a wrong discount refuses.
    assert HerValue(dense_model, reward="sparse").steps_unavailable is None
    dense_model.gamma = 1.0
    with pytest.raises(ValueError, match="gamma"):
        PlanningWrapper(
            dense_model, planner=StepCEM(), value=HerValue(dense_model, reward="sparse")
        )


# ----------------------------------------------------------------------- the objective
def test_plan_steps_scores_every_prefix() -> None:
    chain = np.array([[3.0, 4.0, 5.0]])
    to_goal = np.array([[20.0, 10.0, 2.0, 1.0]])
    np.testing.assert_allclose(plan_steps(chain, to_goal), [[20.0, 13.0, 9.0, 13.0]])


class PlusOneReward(gym.Wrapper):
    """The pointmass's sparse reward moved up by one: 0 far from the goal, 1 at it, as
    Gymnasium-Robotics' PointMaze rewards (the task goes on after the goal)."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward + 1.0, terminated, truncated, info

    def compute_reward(self, achieved_goal, desired_goal, info):
        return self.env.unwrapped.compute_reward(achieved_goal, desired_goal, info) + 1.0


def test_her_adapter_reads_the_levels_of_a_zero_one_sparse_reward() -> None:
    """A 0 / 1 reward is as sparse as a -1 / 0 one: the adapter finds its levels in the
    env and reads a value of ``gamma^(d - 1) / (1 - gamma)`` (reaching the goal with the
    ``d``-th action, then staying) as ``d`` steps, as the -1 / 0 reward's value of the
    same path; the success radius is where the reward turns from 1."""
    value = HerValue(small_her(SAC, "sparse", wrapper_class=PlusOneReward))
    assert value.reward == "sparse" and value.reward_levels == (0.0, 1.0)
    assert value.success_radius == pytest.approx(SUCCESS_DISTANCE)
    gamma, d = value.gamma, np.array([1.0, 5.0, 30.0])
    zero_one = gamma ** (d - 1) / (1 - gamma)
    np.testing.assert_allclose(sparse_reward_steps(value.as_minus_one_zero(zero_one), gamma), d)
    minus_one_zero = -(1 - gamma ** (d - 1)) / (1 - gamma)
    np.testing.assert_allclose(value.as_minus_one_zero(zero_one), minus_one_zero)


def test_direct_plan_wins_in_the_open(test_env, seen) -> None:
    """With no wall in the way no sub-goal can make the straight line shorter."""
    wrapper = oracle_planner(test_env, seen, cem=SMALL_CEM, max_horizon=50, seed=0)
    assert wrapper.problem.max_segment_steps == 50
    obs = {
        "observation": np.array([-3.0, 3.0]),
        "achieved_goal": np.array([-3.0, 3.0]),
        "desired_goal": np.array([3.0, 3.0]),
    }
    plan = first_plan(wrapper, obs)
    assert len(plan.subgoals) == 0
    assert plan.reason.startswith("direct")
    assert plan.direct_steps == pytest.approx(24.0)


@pytest.mark.parametrize("planner_name", ["cem", "graph"])
def test_a_direct_plan_that_failed_from_here_gives_way_to_sub_goals(
    test_env, seen, planner_name
) -> None:
    """In the open the direct plan wins, until going straight failed from here: then a
    plan whose last segment starts away from the failure wins."""
    cem = SMALL_CEM if planner_name == "cem" else None
    wrapper = oracle_planner(test_env, seen, planner_name, cem=cem, max_horizon=50, seed=0)
    start, goal = np.array([-3.0, 3.0]), np.array([3.0, 3.0])
    obs = {"observation": start, "achieved_goal": start, "desired_goal": goal}
    assert len(first_plan(wrapper, obs).subgoals) == 0
    failures = failures_of((start, goal))  # a radius of FAILED_REGION_FRACTION x 6 round both
    plan = first_plan(wrapper, obs, failures)
    assert len(plan.subgoals) >= 1
    chain = np.vstack([start, plan.subgoals, goal])
    assert not failures.repeats(chain[:-1], chain[1:]).any()


def test_subgoals_lead_round_the_wall_and_solve_the_test_task(test_env, seen) -> None:
    """The default planner around the greedy controller (which cannot get round a wall on
    its own) with the oracle's step counts: CEM's sub-goals lead round the U in at least 8
    of 10 episodes (it sometimes misses the narrow gap below a wall's corner), each one
    it solves within 1.6 times the shortest path."""
    wrapper = oracle_planner(test_env, seen, is_valid=geometry.is_valid_state, seed=0)
    assert isinstance(wrapper.planner, StepCEM)  # the default planner
    assert isinstance(wrapper.follower, SubgoalFollower)
    solved = 0
    for seed in range(10):
        obs, _ = test_env.reset(seed=seed)
        for step in range(test_env.spec.max_episode_steps):
            action, _ = wrapper.predict(obs, episode_start=np.array([step == 0]))
            obs, _, _, _, info = test_env.step(action)
            if info["is_success"]:
                break
        solved += info["is_success"]
        if not info["is_success"]:
            continue
        plans = wrapper.episode_plans[0]
        assert 1 <= len(plans[0].subgoals) <= wrapper.planner.max_subgoals
        straight = np.linalg.norm(plans[0].goal - plans[0].start) / geometry.MAX_STEP
        assert plans[0].direct_steps > 1.5 * straight  # going straight runs into the wall
        assert "sub-goals" in plans[0].reason
        oracle = geometry.min_steps(plans[0].start, plans[0].goal)
        assert step + 1 <= 1.6 * oracle
    assert solved >= 8, solved


def test_cem_from_the_graphs_path_refines_it(test_env, seen) -> None:
    """``StepCEM(start=GraphStart())``: CEM's first mean is the graph's shortest path
    (thinned to ``max_subgoals`` with its last waypoint kept, padded with the goal), which
    CEM scores, so its plan is never slower by the value than that path; and it solves
    the test task."""
    wrapper = oracle_planner(
        test_env,
        seen,
        StepCEM(start=GraphStart(), cem_kwargs=SMALL_CEM),
        is_valid=geometry.is_valid_state,
        seed=0,
    )
    graph_start, problem = wrapper.planner.start, wrapper.problem
    n = wrapper.planner.max_subgoals
    assert graph_start.graph is not None and graph_start.spacing > 0
    obs, _ = test_env.reset(seed=0)
    one = {key: np.asarray(value, dtype=float) for key, value in obs.items()}
    direct_steps = problem.steps(
        one["observation"][None], one["achieved_goal"][None], one["desired_goal"][None]
    )
    direct = float(problem.cost(direct_steps)[0])  # as the planner ranks it
    path = graph_start.graph.search(one, direct)[0]
    population = wrapper.planner.cem(n).population_size
    start = graph_start.start(problem, one, n, None, direct, None, population)
    assert start.std == graph_start.spacing
    # the spread is the seen states' own spacing, not the nodes' (spread over the data,
    # they lie farther apart than the data do)
    another_draw = seen_spacing(problem, graph_start.n_nodes, seed=1)
    assert graph_start.spacing == pytest.approx(another_draw, rel=0.25)
    assert graph_start.spacing < 0.8 * graph_start.graph.node_spacing()
    mean = start.mean.reshape(n, 2)
    if len(path) <= n:
        np.testing.assert_array_equal(mean[: len(path)], path)
        padding = np.tile(one["desired_goal"], (n - len(path), 1))
        np.testing.assert_array_equal(mean[len(path) :], padding)
    else:
        np.testing.assert_array_equal(mean[-1], path[-1])
    path_steps = problem.chain_steps(one, path).sum()
    plan = first_plan(wrapper, one)
    assert plan.segment_steps.sum() <= path_steps + 1e-9
    for step in range(100):
        action, _ = wrapper.predict(obs, episode_start=np.array([step == 0]))
        obs, _, _, _, info = test_env.step(action)
        if info["is_success"]:
            break
    assert info["is_success"]


def test_graph_start_thins_a_long_path_keeping_its_last_waypoint(test_env, seen) -> None:
    wrapper = oracle_planner(
        test_env, seen, StepCEM(max_subgoals=2, start=GraphStart(), cem_kwargs=SMALL_CEM)
    )
    graph_start = wrapper.planner.start
    chain = np.array([[float(i), 0.0] for i in range(5)])
    graph_start.graph.search = lambda observation, direct, cut=None: (chain, 0.0, "")
    obs = {"desired_goal": np.array([9.0, 9.0])}
    start = graph_start.start(wrapper.problem, obs, 2, None, 0.0, None, 10)
    np.testing.assert_array_equal(start.mean.reshape(2, 2), chain[[2, 4]])


def test_reached_subgoal_replans(test_env, seen) -> None:
    # segments trusted for 25 steps: the oracle's run up to 20, none overruns its budget
    wrapper = oracle_planner(
        test_env,
        seen,
        cem=SMALL_CEM,
        max_horizon=25,
        is_valid=geometry.is_valid_state,
        seed=0,
    )
    obs, _ = test_env.reset(seed=0)
    for step in range(60):
        action, _ = wrapper.predict(obs, episode_start=np.array([step == 0]))
        obs, _, _, _, _ = test_env.step(action)
    plans = wrapper.episode_plans[0]
    assert len(plans) >= 2
    # Each replanning happened where the previous plan's first sub-goal was reached.
    for previous, plan in zip(plans, plans[1:]):
        if len(previous.subgoals):
            gap = np.linalg.norm(plan.start - previous.subgoals[0])
            assert gap <= wrapper.follower.reach_steps * geometry.MAX_STEP + 1e-6


def test_budget_overrun_replans(test_env, seen) -> None:
    """A policy that never moves overruns every segment's budget: the plan is redone."""

    class Frozen(GreedyController):
        def predict(self, obs, state=None, episode_start=None, deterministic=False):
            return np.zeros_like(obs["desired_goal"], dtype=np.float32), state

    wrapper = PlanningWrapper(
        Frozen(test_env),
        planner=StepCEM(cem_kwargs=SMALL_CEM),
        space=SubgoalSpace(seen_states=seen, is_valid=geometry.is_valid_state),
        follower=SubgoalFollower(budget_factor=1.0),
        value=oracle_steps_value(test_env),
        seed=0,
    )
    obs, _ = test_env.reset(seed=0)
    for step in range(40):
        wrapper.predict(obs, episode_start=np.array([step == 0]))
    plans = wrapper.episode_plans[0]
    assert len(plans) >= 2
    expected = plans[0].segment_steps[0]
    assert plans[1].step == wrapper.follower.budget(expected)


def test_calibrated_tolerances_scale_with_the_tdms_error_floor(seen) -> None:
    env = make_vec_env(TRAIN_ID, n_envs=1, seed=0)
    model = small_tdm(env, seed=0)
    states = {key: value[:200] for key, value in seen.items()}
    last_biases = model.policy.critic.q_nets.biases[-1]
    with th.no_grad():  # an untrained TDM values its own state about 0: give it an error
        last_biases.sub_(0.5)
    tolerance, reach = calibrated_tolerances(model, states)
    goals = th.as_tensor(states["achieved_goal"])
    floor = float(th.median(-model.value(goals, goals, model.max_tau)))
    assert tolerance == pytest.approx(0.8 * floor, rel=1e-3)
    assert reach == pytest.approx(4.0 * floor, rel=1e-3)
    with th.no_grad():  # a TDM that leaves more value at its goal gets larger tolerances
        last_biases.sub_(1.0)
    assert calibrated_tolerances(model, states)[1] > reach + 1.0
    with pytest.raises(ValueError, match="at least one seen state"):
        calibrated_tolerances(model, {key: value[:0] for key, value in seen.items()})


# ---------------------------------------------------------------------- failure memory
def test_a_segment_repeats_a_failure_near_both_of_its_ends() -> None:
    where, subgoal = np.array([0.0, 0.0]), np.array([2.0, 0.0])
    radius = FAILED_REGION_FRACTION * 2.0
    failures = [(where, subgoal)]
    offsets = np.array([0.0, 0.9, -0.9, 1.1]) * radius
    targets = subgoal + np.stack([offsets, np.zeros(4)], axis=1)
    sources = np.zeros_like(targets)
    np.testing.assert_array_equal(
        repeats_failure(failures, sources, targets), [True, True, True, False]
    )
    far_sources = sources + [0.0, 1.1 * radius]
    np.testing.assert_array_equal(repeats_failure(failures, far_sources, targets), False)
    np.testing.assert_array_equal(repeats_failure([], sources, targets), False)
    # a wider region (FailureMemory's region) rules out the farthest target too
    np.testing.assert_array_equal(
        repeats_failure(failures, sources, targets, fraction=1.2 * FAILED_REGION_FRACTION), True
    )
    # an episode's record asks the same at its region, and is falsy while empty
    record = failures_of((where, subgoal))
    assert record and not Failures()
    np.testing.assert_array_equal(record.repeats(sources, targets), [True, True, True, False])


def test_repeats_failure_broadcasts_every_source_with_every_target() -> None:
    rng = np.random.default_rng(0)
    failures = [(rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2)) for _ in range(5)]
    sources, targets = rng.uniform(-3, 3, (40, 2)), rng.uniform(-3, 3, (30, 2))
    pairwise = repeats_failure(failures, sources[:, None], targets[None, :], fraction=0.8)
    rows = repeats_failure(
        failures, np.repeat(sources, 30, 0), np.tile(targets, (40, 1)), fraction=0.8
    )
    assert pairwise.shape == (40, 30) and pairwise.any()
    np.testing.assert_array_equal(pairwise, rows.reshape(40, 30))


def test_failed_region_is_the_wrappers_repeat_radius(test_env, seen) -> None:
    wrapper = oracle_planner(test_env, seen, cem=SMALL_CEM, failures=FailureMemory(region=0.25))
    assert oracle_planner(test_env, seen, cem=SMALL_CEM).failures.region == FAILED_REGION_FRACTION
    assert oracle_planner(test_env, seen, cem=SMALL_CEM, failures=False).failures is None
    wrapper.predict(test_env.reset(seed=0)[0])
    failures = wrapper._envs[0].failures  # the episode's record, at the wrapper's region
    assert failures.region == 0.25 and not failures
    failures.add(np.array([0.0, 0.0]), np.array([2.0, 0.0]))
    targets = np.array([[2.4, 0.0], [2.6, 0.0]])  # within 0.5 (= 0.25 x 2) of the sub-goal
    np.testing.assert_array_equal(failures.repeats(np.zeros((2, 2)), targets), [1, 0])
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="region"):
            oracle_planner(test_env, seen, failures=FailureMemory(region=bad))


def lying_steps(observation, achieved_goal, desired_goal):
    """The oracle's steps, except that from the upper half of the U's inside it claims a
    patch left of the left arm as near as in the open (the greedy controller only pushes
    into the wall)."""
    steps = straight_line_steps(observation, achieved_goal, desired_goal)
    inside = (np.abs(achieved_goal[:, 0]) < 1.0) & (achieved_goal[:, 1] > -1.5)
    patch = (desired_goal[:, 0] < -3.0) & (np.abs(desired_goal[:, 1] + 1.0) < 0.5)
    straight = np.linalg.norm(desired_goal - achieved_goal, axis=-1) / geometry.MAX_STEP
    return np.where(inside & patch, np.maximum(straight, 1.0), steps)


def in_lying_patch(points: np.ndarray) -> np.ndarray:
    return (points[..., 0] < -3.0) & (np.abs(points[..., 1] + 1.0) < 0.5)


def run_lied_to_episode(test_env, seen, planner_name: str, failures: bool):
    """One test-task episode of the greedy controller planned for with ``lying_steps``."""
    wrapper = PlanningWrapper(
        GreedyController(test_env),
        planner=planner_name,
        space=SubgoalSpace(seen_states=seen, is_valid=geometry.is_valid_state),
        # segments trusted for 25 steps: the lie is a 25-step segment away from the start
        value=steps_value(test_env, lying_steps, max_horizon=25),
        failures=failures,
        seed=0,
    )
    obs, _ = test_env.reset(seed=0)
    episode_start, done = True, False
    while not done:
        action, _ = wrapper.predict(obs, episode_start=np.array([episode_start]))
        obs, _, terminated, truncated, info = test_env.step(action)
        episode_start, done = False, terminated or truncated
    return wrapper.episode_plans[0], info["is_success"]


@pytest.mark.parametrize("planner_name", ["cem", "graph"])
def test_a_sub_goal_that_failed_is_not_tried_again_from_there(test_env, seen, planner_name) -> None:
    """A value that is wrong about one patch of sub-goals: the policy gets stuck on the
    way there; the planner then leaves the patch out of plans made near where it failed,
    and reaches the goal."""
    plans, success = run_lied_to_episode(test_env, seen, planner_name, failures=True)
    failed = plans[0].subgoals[0]
    assert in_lying_patch(failed)  # the lie is what the planner takes first
    # the segment began at the episode's start and got stuck where the plan was redone
    failures = [(plans[0].start, failed), (plans[1].start, failed)]
    for plan in plans[1:]:
        chain = np.vstack([plan.start, plan.subgoals])
        assert not repeats_failure(failures, chain[:-1], chain[1:]).any()
    assert success


def test_without_a_failure_memory_the_graph_retries_the_failed_sub_goal(test_env, seen) -> None:
    """The same episode with ``failures=False``: the (deterministic) graph keeps sending
    the policy into the wall."""
    plans, success = run_lied_to_episode(test_env, seen, "graph", failures=False)
    assert all(in_lying_patch(plan.subgoals).any() for plan in plans)
    assert not success


def test_a_reached_sub_goal_is_not_passed_for_a_target_that_failed_from_here(
    test_env, seen
) -> None:
    """The value calls a sub-goal round the corner one step away (it is not): passing it
    would aim the policy, from where it got stuck, at the target it failed to reach from
    there; the sub-goal is pursued instead. Away from the failure, it is passed."""
    here, corner, beyond = np.array([-3.0, -2.5]), np.array([-2.4, -3.4]), np.array([-1.4, -3.2])

    def steps(observation, achieved_goal, desired_goal):
        straight = np.linalg.norm(desired_goal - achieved_goal, axis=-1) / geometry.MAX_STEP
        lie = (np.linalg.norm(achieved_goal - here, axis=-1) < 0.3) & (
            np.linalg.norm(desired_goal - corner, axis=-1) < 0.3
        )
        return np.where(lie, 1.0, np.maximum(straight, 1.0))

    wrapper = PlanningWrapper(
        GreedyController(test_env),
        space=SubgoalSpace(seen_states=seen),
        value=steps_value(test_env, steps),
    )
    goal = np.array([0.0, -1.0])

    def target_from(point: np.ndarray, failures: Failures) -> np.ndarray:
        state = EpisodeState(
            goal=goal, failures=failures, subgoals=np.array([corner, beyond]), steps_left=5
        )
        state.segment_start = point
        observation = {"observation": point, "achieved_goal": point, "desired_goal": goal}
        return follow(wrapper, state, observation, planned=True)

    failed_here = failures_of((here, beyond))
    np.testing.assert_array_equal(target_from(here, Failures()), beyond)  # the lie passes it
    np.testing.assert_array_equal(target_from(here, failed_here), corner)
    elsewhere = here + [0.0, 0.05]  # still the lie, within the failure's region
    np.testing.assert_array_equal(target_from(elsewhere, failed_here), corner)
    with_failure_far = failures_of((np.array([3.0, 3.0]), beyond))
    np.testing.assert_array_equal(target_from(here, with_failure_far), beyond)


def test_going_straight_counts_as_failed_only_if_it_got_nowhere(test_env, seen) -> None:
    """A direct segment over its budget is recorded as a failure only while the value
    still expects more than ``STUCK_FRACTION`` of its planned steps (a slow policy that
    is getting there keeps its direct plan)."""
    wrapper = PlanningWrapper(
        GreedyController(test_env),
        planner=StepCEM(cem_kwargs=SMALL_CEM),
        space=SubgoalSpace(seen_states=seen),
        value=steps_value(test_env, straight),
        seed=0,
    )
    start, goal = np.array([-3.0, 3.0]), np.array([2.0, 3.0])  # 20 steps in the open

    def failures_after_overrun(at: np.ndarray) -> Failures:
        state = EpisodeState(
            goal=goal, failures=Failures(), subgoals=np.empty((0, 2)), steps_left=0
        )
        state.segment_start, state.segment_steps = start, 20.0
        observation = {"observation": at, "achieved_goal": at, "desired_goal": goal}
        follow(wrapper, state, observation, planned=False)
        assert len(state.plans) == 1  # the overrun redid the plan
        return state.failures

    assert STUCK_FRACTION == 0.5
    assert failures_after_overrun(np.array([0.5, 3.0])).segments == []  # 6 steps left of 20
    stuck = failures_after_overrun(np.array([-1.0, 3.0]))  # 12 steps left of 20
    assert [target.tolist() for _, target in stuck.segments] == [goal.tolist()] * 2


class HorizonRecorder(FunctionValue):
    """The straight-line value with a longest horizon, recording what the policy is told."""

    max_horizon = 26

    def __init__(self, observation_space) -> None:
        super().__init__(lambda *args: -straight(*args[:3]), observation_space, steps_fn=straight)
        self.told: list[int] = []

    def policy_observation(self, observation, goals, steps_left):
        self.told.append(int(steps_left[0]))
        return super().policy_observation(observation, goals, steps_left)


def test_policy_is_told_the_budget_left(test_env, seen) -> None:
    """The sub-goal follower tells the policy the segment's budget, counting down by one
    per step, capped at the value's longest horizon."""
    value = HorizonRecorder(test_env.observation_space)
    wrapper = PlanningWrapper(
        GreedyController(test_env),
        planner=StepCEM(cem_kwargs=SMALL_CEM),
        space=SubgoalSpace(seen_states=seen),
        value=value,
        seed=0,
    )
    start, goal = np.array([-3.0, 3.0]), np.array([2.0, 3.0])  # 20 steps in the open
    obs = {"observation": start, "achieved_goal": start, "desired_goal": goal}
    for step in range(5):
        wrapper.predict(obs, episode_start=np.array([step == 0]))  # standing still
    (plan,) = wrapper.episode_plans[0]
    assert len(plan.subgoals) == 0 and plan.segment_steps[0] == pytest.approx(20.0)
    budget = wrapper.follower.budget(20.0)  # 1.5 * 20 + 1 = 31, over the horizon of 26
    assert budget == 31
    assert value.told == [26, 26, 26, 26, 26]
    wrapper._envs[0].steps_left = 3
    wrapper.predict(obs)
    wrapper.predict(obs)
    assert value.told[-2:] == [3, 2]


def test_defaults_follow_the_time_limit_and_horizon() -> None:
    env = make_vec_env(TRAIN_ID, n_envs=1)
    model = TDM(
        "MultiInputPolicy", env, max_tau=25, policy_kwargs=dict(SMALL_NET), buffer_size=1000
    )
    cem = {"name": "cem", "cem_kwargs": SMALL_CEM}
    with pytest.warns(UserWarning, match="no filled replay buffer"):
        wrapper = PlanningWrapper(model, planner=cem)
    assert wrapper.problem.max_segment_steps == 26 and wrapper.problem.episode_steps == 100
    assert wrapper.planner.max_subgoals == 3  # ceil(100 / 26) - 1
    with pytest.warns(UserWarning, match="no filled replay buffer"):
        long = PlanningWrapper(model, planner=cem, episode_steps=300)
    assert long.planner.max_subgoals == 11
    short_tdm = TDM(
        "MultiInputPolicy", env, max_tau=99, policy_kwargs=dict(SMALL_NET), buffer_size=1000
    )
    with pytest.warns(UserWarning, match="no filled replay buffer"):
        assert PlanningWrapper(short_tdm, planner=cem).planner.max_subgoals == 1


@pytest.mark.parametrize(
    "planner",
    [
        lambda: StepCEM(cem_kwargs=SMALL_CEM),
        lambda: GraphPlanner(n_nodes=40),
        lambda: StepCEM(start=GraphStart(n_nodes=40), cem_kwargs=SMALL_CEM),
    ],
    ids=["cem", "graph", "cem-graph-start"],
)
def test_evaluate_policy_runs_on_every_planner(planner, seen) -> None:
    env = make_vec_env(TRAIN_ID, n_envs=1)
    model = small_tdm(env, seed=0)
    model.learn(300)
    venv = make_vec_env(TEST_ID, n_envs=2, seed=0)
    wrapper = PlanningWrapper(
        model, planner=planner(), space=SubgoalSpace(seen_states=seen), seed=0
    )
    rewards, lengths = evaluate_policy(
        wrapper, venv, n_eval_episodes=2, return_episode_rewards=True
    )
    assert lengths == [100, 100]
    assert wrapper.stats.plans >= 2
    assert 0 <= wrapper.stats.value_seconds <= wrapper.stats.seconds


def test_reach_rule_defaults_to_stopped_for_a_graph_on_a_value_without_horizon(seen) -> None:
    env = make_vec_env(TRAIN_ID, n_envs=1, env_kwargs=dict(reward_type="sparse"))
    her = TD3(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        policy_kwargs=dict(SMALL_NET),
        seed=0,
    )

    def wrap(model, planner, follower=None, seed=None) -> PlanningWrapper:
        space = SubgoalSpace(seen_states=seen)
        return PlanningWrapper(model, planner=planner, space=space, follower=follower, seed=seed)

    graph = wrap(her, GraphPlanner(n_nodes=40), seed=0)
    assert graph.follower.reach_rule == "stopped"
    assert graph.planner.graph.waypoint_steps == graph.follower.reach_steps == 2.0  # walked past
    # the lead: just outside the sparse reward's threshold, probed from the env
    assert graph.follower.lead_distance == pytest.approx(LEAD_FACTOR * SUCCESS_DISTANCE)
    cem = wrap(her, StepCEM(cem_kwargs=SMALL_CEM))
    assert cem.follower.reach_rule == "value" and cem.follower.lead_distance == 0.0
    assert cem.problem.max_segment_steps == SEGMENT_STEPS_WITHOUT_HORIZON == 12
    assert cem.planner.max_subgoals == 8  # ceil(100 / 12) - 1
    tdm = small_tdm(env, seed=0)
    with pytest.warns(UserWarning, match="next_achieved_goal"):
        tdm_graph = wrap(tdm, GraphPlanner(n_nodes=40))
    assert tdm_graph.follower.reach_rule == "value"  # TDM's value counts single steps
    assert tdm_graph.planner.graph.waypoint_steps == 0.0  # seen states without their moves
    with warnings.catch_warnings():  # CEM charges no waypoints: nothing to warn about
        warnings.simplefilter("error")
        wrap(tdm, StepCEM(cem_kwargs=SMALL_CEM))
    moving = {**seen, "next_achieved_goal": seen["achieved_goal"] + 0.1}
    reused = GraphPlanner(n_nodes=40)
    arriving = PlanningWrapper(tdm, planner=reused, space=SubgoalSpace(seen_states=moving))
    assert arriving.value.arrival_steps > 0
    assert arriving.planner.graph.waypoint_steps == arriving.value.arrival_steps
    assert reused.waypoint_steps is None  # resolved at each bind, for each model
    # the waypoint charge follows the value (no horizon), not the follower's rule
    given = wrap(her, GraphPlanner(n_nodes=40), follower=SubgoalFollower(reach_rule="value"))
    assert given.follower.reach_rule == "value" and given.follower.lead_distance == 0.0
    assert given.planner.graph.waypoint_steps == 2.0
    charged = wrap(her, GraphPlanner(n_nodes=40, waypoint_steps=4.0))
    assert charged.planner.graph.waypoint_steps == 4.0


def test_replay_buffer_gives_the_seen_states() -> None:
    env = make_vec_env(TRAIN_ID, n_envs=1, seed=0)
    model = small_tdm(env, seed=0)
    model.learn(250)
    wrapper = PlanningWrapper(model, planner=StepCEM(cem_kwargs=SMALL_CEM))
    assert wrapper.space.support is not None
    stored = model.replay_buffer.observations["achieved_goal"][: model.replay_buffer.pos, 0]
    assert wrapper.space.support(stored).all()
    np.testing.assert_array_equal(wrapper.space.seen_states["achieved_goal"], stored)


def test_no_seen_states_warns(test_env) -> None:
    model = TDM(
        "MultiInputPolicy", gym.make(TRAIN_ID), policy_kwargs=dict(SMALL_NET), buffer_size=1000
    )
    with pytest.warns(UserWarning, match="no filled replay buffer"):
        wrapper = PlanningWrapper(model, planner=StepCEM(cem_kwargs=SMALL_CEM))
    assert wrapper.space.support is None
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="replay buffer"):
        PlanningWrapper(model, planner=GraphPlanner())
    with pytest.warns(UserWarning, match="planning with planner='cem' instead"):
        assert isinstance(PlanningWrapper(model, planner="graph").planner, StepCEM)


def test_projecting_onto_seen_states_puts_cem_sub_goals_on_them(test_env, seen) -> None:
    """``SubgoalSpace(project=SeenStates(...).nearest)`` moves CEM's sub-goals onto seen
    states (none a hair inside a wall); without it (the default) they are only near them."""
    obs, _ = test_env.reset(seed=0)
    snap = SeenStates(seen["achieved_goal"], seed=0)
    for project in (snap.nearest, None):
        wrapper = PlanningWrapper(
            GreedyController(test_env),
            planner=StepCEM(cem_kwargs=SMALL_CEM),
            space=SubgoalSpace(seen_states=seen, project=project),
            value=oracle_steps_value(test_env),
            seed=0,
        )
        plan = first_plan(wrapper, obs)
        assert len(plan.subgoals) >= 1
        on_seen = (plan.subgoals[:, None] == snap.goals[None]).all(-1).any(-1)
        assert on_seen.all() == (project is not None)
        if project is not None:
            assert geometry.is_valid_state(plan.subgoals).all()


# ------------------------------------------------------------------- seen-state support
def test_seen_states_reject_what_was_never_seen() -> None:
    rng = np.random.default_rng(0)
    positions = geometry.sample_valid_states(rng, 4000)
    support = SeenStates(positions, seed=0)
    assert 0 < support.radius < 0.2
    inside_walls = np.array([[-2.0, -1.0], [2.0, -1.0], [0.0, 1.0]])
    assert not support(inside_walls).any()
    assert support(support.goals[:100]).all()
    assert support(np.zeros((3, 4, 2))).shape == (3, 4)
    assert not support(np.array([[np.nan, 0.0]])).any()


def test_seen_states_nearest_is_the_closest_seen_state() -> None:
    rng = np.random.default_rng(1)
    support = SeenStates(geometry.sample_valid_states(rng, 2000), seed=0)
    points = rng.uniform(-4.0, 4.0, size=(300, 2))
    distances = np.linalg.norm(points[:, None] - support.goals[None], axis=-1)
    np.testing.assert_array_equal(support.nearest(points), support.goals[distances.argmin(1)])
    np.testing.assert_array_equal(support.nearest(support.goals[:50]), support.goals[:50])
    assert support.nearest(points.reshape(3, 100, 2)).shape == (3, 100, 2)
    with pytest.raises(ValueError, match="NaN"):
        support.nearest(np.array([[np.nan, 0.0]]))
    with pytest.raises(ValueError, match="NaN"):
        support.nearest_index(np.array([[0.0, np.inf]]), use_index=False)
    with pytest.raises(ValueError, match=r"shape \(n, 2\)"):
        support.nearest_index(np.zeros((4, 3)))


def test_seen_states_radius_ignores_repeated_states() -> None:
    """A buffer where the agent sat still (the same state many times) gets the radius of
    its distinct states, not one shrunk towards zero."""
    distinct = geometry.sample_valid_states(np.random.default_rng(0), 500)
    repeated = np.concatenate([distinct, np.repeat(distinct[:50], 40, axis=0)])
    assert SeenStates(repeated).radius == pytest.approx(SeenStates(distinct).radius)
    with pytest.raises(ValueError, match="2 distinct"):
        SeenStates(np.repeat(distinct[:1], 10, axis=0))


@pytest.mark.parametrize("dim", [1, 2, 4, 8])
def test_seen_states_cell_index_agrees_with_all_pairs(dim: int) -> None:
    """The grid-cell fast path gives the same answer as comparing every pair, also for
    clustered states, far-away points and points exactly on a cell border; above
    CELL_INDEX_MAX_DIM there is no index."""
    rng = np.random.default_rng(dim)
    clusters = rng.normal(size=(20, dim)) * 3
    goals = clusters[rng.integers(20, size=3000)] + 0.1 * rng.normal(size=(3000, dim))
    support = SeenStates(goals, seed=0)
    assert (support.cell_index is not None) == (dim <= CELL_INDEX_MAX_DIM)
    points = np.concatenate(
        [
            goals[:200] + support.radius * rng.uniform(-1.5, 1.5, size=(200, dim)),
            rng.normal(size=(300, dim)) * 4,
            np.round(goals[:50] / support.radius) * support.radius,
            np.full((2, dim), 1e30),
            np.full((2, dim), -1e30),
        ]
    )
    fast, plain = support(points), support.near_all_pairs(points)
    distances = np.linalg.norm(points[:, None] - support.goals[None], axis=-1).min(axis=1)
    on_the_edge = np.abs(distances - support.radius) < 1e-9
    assert 0.05 < fast.mean() < 0.95  # both answers occur often
    np.testing.assert_array_equal(fast[~on_the_edge], plain[~on_the_edge])
    np.testing.assert_array_equal(fast[~on_the_edge], (distances <= support.radius)[~on_the_edge])
    # the nearest seen state too: the cells' answer where one lies within the radius, all
    # pairs for the rest (a tie could pick another state at the same distance)
    nearest = support.nearest_index(points)
    np.testing.assert_allclose(
        np.linalg.norm(points - support.goals[nearest], axis=-1), distances, rtol=1e-12
    )
    np.testing.assert_array_equal(nearest, support.nearest_index(points, use_index=False))


def test_cem_subgoals_stay_near_seen_states(test_env, seen) -> None:
    """A value that says the inside of the walls is a shortcut lures CEM there unless its
    sub-goals are kept near seen states (none lies inside a wall)."""

    def shortcut(observation, achieved_goal, desired_goal):
        into_wall = ~geometry.is_valid_state(desired_goal)
        out_of_wall = ~geometry.is_valid_state(achieved_goal)
        return np.where(into_wall, 1.0, np.where(out_of_wall, 10.0, 30.0))

    def planner(keep_near_seen: bool) -> PlanningWrapper:
        return PlanningWrapper(
            GreedyController(test_env),
            planner=StepCEM(cem_kwargs=SMALL_CEM),
            space=SubgoalSpace(seen_states=seen, keep_near_seen=keep_near_seen),
            value=steps_value(test_env, shortcut, max_horizon=50),
            seed=0,
        )

    obs = test_env.reset(seed=0)[0]
    lured_wrapper = planner(keep_near_seen=False)
    assert lured_wrapper.space.support is None
    lured = first_plan(lured_wrapper, obs)
    assert len(lured.subgoals) and not geometry.is_valid_state(lured.subgoals).all()
    kept = planner(keep_near_seen=True)
    plan = first_plan(kept, obs)
    # Every sub-goal lies within the radius of a seen state: at most that deep in a wall.
    offsets = plan.subgoals[:, None] - seen["achieved_goal"][None]
    radius = kept.space.support.radius
    assert (np.linalg.norm(offsets, axis=-1).min(axis=1) <= radius + 1e-6).all()
    assert radius < 0.2


def test_stopped_rule_passes_a_sub_goal_only_once_the_policy_stops_closing_in(
    test_env, seen
) -> None:
    """The value reads one step to a sub-goal round the corner 1.1 away: by the value
    alone it is passed at once; with ``reach_rule="stopped"`` it is pursued while the
    policy closes in on it, and passed once it stops (or is within a step of it)."""
    here, corner, beyond = np.array([-3.0, -2.5]), np.array([-2.4, -3.4]), np.array([-1.4, -3.2])

    def steps(observation, achieved_goal, desired_goal):
        straight = np.linalg.norm(desired_goal - achieved_goal, axis=-1) / geometry.MAX_STEP
        return np.where(np.linalg.norm(desired_goal - corner, axis=-1) < 0.3, 1.0, straight)

    goal = np.array([0.0, -1.0])

    def target_from(wrapper: PlanningWrapper, point: np.ndarray, came_from: np.ndarray, pursued):
        state = EpisodeState(goal=goal, subgoals=np.array([corner, beyond]), steps_left=5)
        state.segment_start, state.last_achieved = point, came_from
        state.last_target = corner if pursued else None
        observation = {"observation": point, "achieved_goal": point, "desired_goal": goal}
        return follow(wrapper, state, observation, planned=True)

    def wrap(follower=None) -> PlanningWrapper:
        return PlanningWrapper(
            GreedyController(test_env),
            space=SubgoalSpace(seen_states=seen),
            follower=follower,
            value=steps_value(test_env, steps),
        )

    by_value = wrap()
    stopped = wrap(SubgoalFollower(reach_rule="stopped"))
    assert by_value.follower.reach_rule == "value"  # the default here: CEM
    above = here + [0.0, 0.25]
    np.testing.assert_array_equal(target_from(by_value, here, above, False), beyond)
    # first sight, 1.1 away after a 0.25 step: pursued
    np.testing.assert_array_equal(target_from(stopped, here, above, False), corner)
    # closing in (1.3 -> 1.1): pursued on
    np.testing.assert_array_equal(target_from(stopped, here, above, True), corner)
    # pressing against the wall, no nearer than a step ago: passed
    np.testing.assert_array_equal(target_from(stopped, here, here + [0.0, 0.01], True), beyond)
    # within the last step's length of it: passed at first sight
    near = corner + [0.0, 0.2]
    np.testing.assert_array_equal(target_from(stopped, near, near + [0, 0.25], False), beyond)


def threshold_steps(observation, achieved_goal, desired_goal):
    """A sparse-reward value's steps: one to every point within the reward's threshold
    (1.0), full speed beyond it."""
    distance = np.linalg.norm(desired_goal - achieved_goal, axis=-1)
    return np.where(distance <= 1.0, 1.0, distance / geometry.MAX_STEP)


def threshold_planner(
    env: gym.Env,
    seen: dict,
    success_radius: float | None = None,
    reach_rule: str = "stopped",
    lead: bool = True,
    is_valid=None,
) -> PlanningWrapper:
    """The threshold value, whose reward counts ``success_radius`` as reached (None:
    unknown), followed by the ``reach_rule``."""
    value = steps_value(env, threshold_steps)
    value.success_radius = success_radius
    return PlanningWrapper(
        GreedyController(env),
        space=SubgoalSpace(seen_states=seen, is_valid=is_valid),
        follower=SubgoalFollower(reach_rule=reach_rule, lead=lead),
        value=value,
    )


def test_lead_aims_just_past_a_near_sub_goal_on_the_ray_through_it(test_env, seen) -> None:
    assert threshold_planner(test_env, seen).follower.lead_distance == 0.0  # no radius known
    # the lead distance is derived: LEAD_FACTOR (1.2) x the reward's success radius, with
    # the stopped rule (which holds sub-goals the value calls reached) and the lead on
    wrapper = threshold_planner(test_env, seen, success_radius=1.0)
    assert wrapper.follower.lead_distance == pytest.approx(LEAD_FACTOR * 1.0) == 1.2
    for rule, lead in (("value", True), ("stopped", False)):
        unled = threshold_planner(test_env, seen, 1.0, reach_rule=rule, lead=lead)
        assert unled.follower.lead_distance == 0.0
    here = np.array([2.0, 2.0])
    lead = wrapper.follower.lead
    np.testing.assert_allclose(lead(here, np.array([2.5, 2.0])), [3.2, 2.0])
    np.testing.assert_array_equal(lead(here, np.array([2.0, 0.5])), [2.0, 0.5])  # far
    np.testing.assert_array_equal(lead(here, here), here)
    # a direction, not a sub-goal: not clipped to the goal bounds, not checked for validity
    walled = threshold_planner(test_env, seen, 1.0, is_valid=lambda p: p[..., 0] < 3)
    end = np.array([geometry.ARENA_HIGH, 2.0])
    np.testing.assert_allclose(
        walled.follower.lead(end - [0.5, 0.0], end - [0.4, 0.0]), end + [0.7, 0]
    )


def closest_approach_to_held_subgoal(wrapper: PlanningWrapper) -> float:
    """Walks a policy that stands still once its target is within the reward's
    threshold (what a sparse-reward HER policy learns) from 2.0 before a sub-goal on to
    the goal behind it, and returns how near it came to the sub-goal before passing it."""
    position, subgoal, goal = np.array([-1.0, 3.0]), np.array([1.0, 3.0]), np.array([1.0, 0.0])
    state = EpisodeState(goal=goal, subgoals=np.array([subgoal, goal]), steps_left=100)
    state.segment_start, closest = position, np.inf
    for _ in range(40):
        closest = min(closest, float(np.linalg.norm(position - subgoal)))
        observation = {"observation": position, "achieved_goal": position, "desired_goal": goal}
        aim = follow(wrapper, state, observation, planned=True)
        if len(state.subgoals) == 1:
            return closest
        offset = aim - position
        distance = float(np.linalg.norm(offset))
        if distance > 1.0:  # satisfied within the threshold
            position = position + offset * min(1.0, geometry.MAX_STEP / distance)
        state.steps_left -= 1
    raise AssertionError("the sub-goal was never passed")


def test_lead_walks_a_sparse_reward_policy_through_its_sub_goal(test_env, seen) -> None:
    """Without the lead the policy stops at the threshold, 1.0 short of a sub-goal the
    value calls reached, and the stopped rule passes it there; led, it walks on until it
    is within a step of it."""
    led = threshold_planner(test_env, seen, success_radius=1.0)
    assert closest_approach_to_held_subgoal(led) <= geometry.MAX_STEP
    unled = threshold_planner(test_env, seen)
    assert closest_approach_to_held_subgoal(unled) == pytest.approx(1.0)


# -------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "planner, follower, match",
    [
        ("rrt", None, r"planner must be one of \['cem', 'graph', 'paper'\]"),
        ({"name": "cem", "max_subgoals": 0}, None, "max_subgoals"),
        ({"name": "cem", "max_subgoals": float("nan")}, None, "max_subgoals"),
        ({"name": "cem", "max_subgoals": 2.5}, None, "max_subgoals"),
        ("cem", dict(reach_steps=0.5), "reach_steps"),
        ("cem", dict(reach_rule="sometimes"), "reach_rule"),
        ("cem", dict(budget_factor=0.5), "budget_factor"),
        # the graph's waypoint charge and the paper's prior belong to those planners
        ({"name": "cem", "waypoint_steps": 1.0}, None, r"argument\(s\) \['waypoint_steps'\]"),
        ({"name": "cem", "prior_weight": 0.1}, None, r"argument\(s\) \['prior_weight'\]"),
        ({"name": "graph", "waypoint_steps": -1.0}, None, "waypoint_steps must be finite"),
        ({"name": "graph", "waypoint_steps": np.inf}, None, "waypoint_steps must be finite"),
        ({"name": "cem", "start": "graf"}, None, r"start must be one of"),
    ],
)
def test_bad_parameters(test_env, seen, planner, follower, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        oracle_planner(
            test_env,
            seen,
            planner,
            follower=None if follower is None else SubgoalFollower(**follower),
        )


def test_no_valid_subgoal_plans_direct(test_env, seen) -> None:
    wrapper = oracle_planner(
        test_env, seen, cem=SMALL_CEM, is_valid=lambda p: np.zeros(p.shape[:-1], dtype=bool)
    )
    obs = test_env.reset(seed=0)[0]
    plan = first_plan(wrapper, obs)
    assert len(plan.subgoals) == 0
    assert plan.reason == "direct: CEM found no candidate with valid sub-goals"
    # going straight failed from here before: still the fallback, and the reason says so
    failed = first_plan(wrapper, obs, failures_of((obs["achieved_goal"], obs["desired_goal"])))
    assert len(failed.subgoals) == 0
    assert failed.reason.endswith(
        "(going straight failed from here before; no plan avoids the failures)"
    )


def test_a_value_without_steps_plans_as_the_paper_or_is_refused(test_env) -> None:
    """A function without ``steps_fn``: the preset ``"cem"`` (the default) falls back to
    the paper's planner with one warning; a step planner, the graph start or the sub-goal
    follower given explicitly refuses it."""

    def no_steps(observation, achieved_goal, desired_goal, horizon):
        return -np.ones(len(observation))

    controller = GreedyController(test_env)
    with pytest.warns(UserWarning) as caught:
        wrapper = PlanningWrapper(controller, value=no_steps)
    assert len(caught) == 1
    assert "planner='paper'" in str(caught[0].message) and "no steps_fn" in str(caught[0].message)
    assert isinstance(wrapper.planner, PaperCEM)
    for planner, follower, match in [
        (StepCEM(), None, "StepCEM plans by the steps the policy takes: .*no steps_fn"),
        (GraphPlanner(), None, "GraphPlanner plans by the steps the policy takes"),
        (PaperCEM(start=GraphStart()), None, "GraphStart builds a graph by the policy's steps"),
        (PaperCEM(), SubgoalFollower(), "SubgoalFollower needs the steps the policy takes"),
    ]:
        with pytest.raises(ValueError, match=match):
            PlanningWrapper(
                controller,
                planner=planner,
                space=SubgoalSpace(keep_near_seen=False),
                follower=follower,
                value=no_steps,
            )


def test_nan_steps_raise(test_env, seen) -> None:
    broken = FunctionValue(
        lambda o, a, d, h: np.zeros(len(o)),
        test_env.observation_space,
        steps_fn=lambda o, a, d: np.full(len(o), np.nan),
    )
    with pytest.raises(FloatingPointError, match="NaN"):  # the graph's edges, when built
        PlanningWrapper(
            GreedyController(test_env), space=SubgoalSpace(seen_states=seen), value=broken
        )
    wrapper = PlanningWrapper(
        GreedyController(test_env),
        planner=StepCEM(cem_kwargs=SMALL_CEM),
        space=SubgoalSpace(seen_states=seen),
        value=broken,
    )
    with pytest.raises(FloatingPointError, match="NaN"):  # CEM's first plan
        wrapper.predict(test_env.reset(seed=0)[0])


def test_steps_of_wrong_shape_raise(test_env, seen) -> None:
    broken = FunctionValue(
        lambda o, a, d, h: np.zeros(len(o)),
        test_env.observation_space,
        steps_fn=lambda o, a, d: np.ones(3),
    )
    with pytest.raises(ValueError, match="steps have shape"):  # the graph's edges
        PlanningWrapper(
            GreedyController(test_env), space=SubgoalSpace(seen_states=seen), value=broken
        )
    wrapper = PlanningWrapper(
        GreedyController(test_env),
        planner=StepCEM(cem_kwargs=SMALL_CEM),
        space=SubgoalSpace(seen_states=seen),
        value=broken,
    )
    with pytest.raises(ValueError, match="steps have shape"):
        wrapper.predict(test_env.reset(seed=0)[0])


# ------------------------------------------------------ the defaults on trained models
def trained(algo, reward_type: str, **kwargs):
    """``algo`` (with ``HerReplayBuffer`` unless TDM) with tiny networks after 300 steps
    on the pointmass with ``reward_type``, the first 100 filling the buffer."""
    env = make_vec_env(TRAIN_ID, n_envs=1, seed=0, env_kwargs=dict(reward_type=reward_type))
    if algo is not TDM:
        kwargs["replay_buffer_class"] = HerReplayBuffer
    model = algo(
        "MultiInputPolicy",
        env,
        policy_kwargs=dict(net_arch=[16]),
        buffer_size=1000,
        learning_starts=100,
        seed=0,
        **kwargs,
    )
    model.learn(300)
    return model


def evaluate_at_the_defaults(model, reward_type: str):
    """``PlanningWrapper(model)`` at its defaults, the UserWarnings it gave, after one
    ``evaluate_policy`` episode on the pointmass with ``reward_type``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        wrapper = PlanningWrapper(model)
    venv = make_vec_env(TRAIN_ID, n_envs=1, seed=1, env_kwargs=dict(reward_type=reward_type))
    _, lengths = evaluate_policy(wrapper, venv, n_eval_episodes=1, return_episode_rewards=True)
    assert lengths == [100]
    assert wrapper.stats.plans >= 1 and wrapper.last_episode_plans[0]
    return wrapper, [w for w in caught if issubclass(w.category, UserWarning)]


def check_the_planner(wrapper: PlanningWrapper, caught: list, has_steps: bool) -> None:
    """Graph search by step counts where the value has them; else the paper's planner,
    with exactly one warning that says so."""
    if has_steps:
        assert [str(w.message) for w in caught] == []
        assert isinstance(wrapper.planner, GraphPlanner)
        assert isinstance(wrapper.follower, SubgoalFollower)
    else:
        assert len(caught) == 1, [str(w.message) for w in caught]
        assert "planner='paper'" in str(caught[0].message)
        assert isinstance(wrapper.planner, PaperCEM)
        assert isinstance(wrapper.follower, ScheduleFollower)


@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
@pytest.mark.parametrize("algo", [TD3, DDPG, SAC])
def test_the_defaults_evaluate_a_her_model(algo, reward_type: str) -> None:
    """A dense reward's value has no step counts: the default planner becomes the paper's."""
    model = trained(algo, reward_type)
    wrapper, caught = evaluate_at_the_defaults(model, reward_type)
    assert wrapper.value.reward == reward_type  # detected from the env
    check_the_planner(wrapper, caught, has_steps=reward_type == "sparse")


@pytest.mark.parametrize(
    "reward_type, vectorized", [("dense", True), ("sparse", True), ("dense", False)]
)
def test_the_defaults_evaluate_a_tdm(reward_type: str, vectorized: bool) -> None:
    """A vectorized TDM counts steps whatever the env's reward; a scalar one does not."""
    model = trained(TDM, reward_type, vectorized=vectorized)
    wrapper, caught = evaluate_at_the_defaults(model, reward_type)
    assert isinstance(wrapper.value, TDMValue)
    check_the_planner(wrapper, caught, has_steps=vectorized)
    if vectorized:  # calibrated on the replay buffer's states
        assert wrapper.value.tolerance > 0 and wrapper.value.reach > 0


def test_the_default_graph_without_seen_states_plans_with_cem(tmp_path) -> None:
    """A model loaded without its replay buffer has no seen states to build a graph on:
    the default preset becomes ``"cem"``, with one warning naming the fix; a
    ``GraphPlanner`` passed in still refuses, naming it too."""
    trained(TDM, "dense").save(tmp_path / "tdm.zip")
    model = TDM.load(tmp_path / "tdm.zip", device="cpu")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        wrapper = PlanningWrapper(model, episode_steps=100)
    messages = [str(w.message) for w in caught if "planner=" in str(w.message)]
    assert len(messages) == 1 and "load_replay_buffer" in messages[0], messages
    assert isinstance(wrapper.planner, StepCEM)
    with pytest.raises(ValueError, match="load_replay_buffer"):
        PlanningWrapper(model, planner=GraphPlanner(), episode_steps=100)


def test_arrival_steps_are_the_tolerance_at_top_speed_and_scale_free() -> None:
    """A TDM's count stops ``tolerance`` short of arriving: that stretch at the agent's top
    speed (the 90th percentile of its seen moves) is what a graph charges each waypoint.
    Coordinates times 4 or a reward scale of 4 leave it unchanged; without seen moves it
    is unknown (None)."""
    from sb3_ptp.planning.values import arrival_steps

    env = make_vec_env(TRAIN_ID, n_envs=1, seed=0)
    rng = np.random.default_rng(0)
    goals = rng.uniform(-3, 3, (500, 2))
    moves = np.column_stack([rng.uniform(0.0, 0.5, 500), np.zeros(500)])  # 90%: 0.45
    seen = {"achieved_goal": goals, "next_achieved_goal": goals + moves}
    for scale, reward_scale in ((1.0, 1.0), (4.0, 1.0), (1.0, 4.0)):
        model = TDM(
            "MultiInputPolicy",
            env,
            max_tau=5,
            policy_kwargs=dict(net_arch=[8]),
            reward_scale=reward_scale,
        )
        value = TDMValue(model)
        value.calibrate({key: scale * points for key, points in seen.items()})
        speed = reward_scale * scale * np.percentile(moves[:, 0], 90)
        assert value.arrival_steps == pytest.approx(value.tolerance / speed)
        assert value.arrival_steps == pytest.approx(0.04 * 4.0 / 0.45, rel=0.05)
    assert arrival_steps(value, {"achieved_goal": goals}) is None
    assert arrival_steps(value, None) is None


def test_spread_tolerances_scale_with_the_coordinates_and_the_reward() -> None:
    """The default tolerances are fractions of the mean distance between seen states,
    in the value's units: coordinates times 4 give tolerances times 4, and so does a
    reward scale of 4; fewer than two distinct places are refused."""
    from sb3_ptp.planning import spread_tolerances
    from sb3_ptp.planning.values import REACH_PER_SPREAD, TOLERANCE_PER_SPREAD

    env = make_vec_env(TRAIN_ID, n_envs=1, seed=0)
    model = TDM("MultiInputPolicy", env, max_tau=5, policy_kwargs=dict(net_arch=[8]))
    rng = np.random.default_rng(0)
    seen = {"achieved_goal": rng.uniform(-3, 3, (500, 2))}
    tolerance, reach = spread_tolerances(TDMValue(model), seen)
    assert reach / tolerance == pytest.approx(REACH_PER_SPREAD / TOLERANCE_PER_SPREAD)
    # uniform on a square of side 6: the mean L1 distance of two points is 2 x 6 / 3 = 4
    assert reach == pytest.approx(REACH_PER_SPREAD * 4.0, rel=0.05)
    scaled = spread_tolerances(TDMValue(model), {"achieved_goal": 4 * seen["achieved_goal"]})
    np.testing.assert_allclose(scaled, (4 * tolerance, 4 * reach))
    rewarded = TDM(
        "MultiInputPolicy",
        env,
        max_tau=5,
        policy_kwargs=dict(net_arch=[8]),
        reward_scale=4.0,
    )
    np.testing.assert_allclose(spread_tolerances(TDMValue(rewarded), seen), scaled)
    euclidean = spread_tolerances(TDMValue(model, reduction="norm"), seen)
    assert euclidean[1] < reach  # the Euclidean distance is the shorter
    with pytest.raises(ValueError, match="more than one place"):
        spread_tolerances(TDMValue(model), {"achieved_goal": np.ones((10, 2))})
