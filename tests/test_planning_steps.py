"""PlanningWrapper with the step-count objective: value adapters' step counts, plans of
0 .. max_subgoals sub-goals with the direct plan always a candidate, switching at reached
sub-goals, the seen-state support, and bad input."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from planning_helpers import GreedyController
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.her import HerReplayBuffer

from gym_ptp import geometry
from gym_ptp.envs.pointmass import SUCCESS_DISTANCE
from sb3_ptp.planning import (
    FunctionValue,
    HerValue,
    PlanningWrapper,
    SeenStates,
    TDMValue,
    calibrated_tolerances,
    plan_steps,
    repeats_failure,
    sparse_reward_steps,
    tdm_steps,
)
from sb3_ptp.planning.plans import FAILED_REGION_FRACTION
from sb3_ptp.planning.support import CELL_INDEX_MAX_DIM
from sb3_ptp.planning.wrapper import SEGMENT_STEPS_WITHOUT_HORIZON, STUCK_FRACTION, _EnvPlanState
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


def oracle_steps_value(env: gym.Env) -> FunctionValue:
    def value(observation, achieved_goal, desired_goal, horizon):
        return -straight_line_steps(observation, achieved_goal, desired_goal)

    return FunctionValue(value, env.observation_space, steps_fn=straight_line_steps)


def oracle_planner(env: gym.Env, seen: dict, **kwargs) -> PlanningWrapper:
    """The greedy controller planned for with the oracle's step counts."""
    return PlanningWrapper(
        GreedyController(env), value_fn=oracle_steps_value(env), seen_states=seen, **kwargs
    )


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
    model = TDM(
        "MultiInputPolicy", gym.make(TRAIN_ID), policy_kwargs=dict(SMALL_NET), buffer_size=1000
    )
    adapter = TDMValue(model, n_horizons=3)
    assert adapter.horizons.tolist() == [9, 17, 26]
    points = seen["achieved_goal"][:10]
    steps = adapter.steps(points, points, points[::-1])
    assert steps.shape == (10,) and (steps >= 1).all() and np.isfinite(steps).all()
    for bad in (1, float("nan"), "8"):
        with pytest.raises(ValueError, match="n_horizons"):
            TDMValue(model, n_horizons=bad)
    with pytest.raises(ValueError, match="reach"):
        TDMValue(model, reach=0.0)


@pytest.mark.parametrize("algo", [TD3, SAC])
def test_her_adapter_counts_steps_only_for_a_sparse_reward(algo) -> None:
    def build(reward_type: str):
        env = make_vec_env(TRAIN_ID, n_envs=1, env_kwargs=dict(reward_type=reward_type))
        return algo(
            "MultiInputPolicy",
            env,
            replay_buffer_class=HerReplayBuffer,
            policy_kwargs=dict(SMALL_NET),
            learning_starts=100,
            seed=0,
        )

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
    with pytest.raises(ValueError, match="reward is dense"):
        PlanningWrapper(dense_model)
    with pytest.raises(NotImplementedError, match="reward is dense"):
        HerValue(dense_model).steps(points, points, points)
    # Told that the reward is sparse, the adapter believes it; a wrong discount refuses.
    assert HerValue(dense_model, reward="sparse").steps_unavailable is None
    dense_model.gamma = 1.0
    with pytest.raises(ValueError, match="gamma"):
        PlanningWrapper(dense_model, value_fn=HerValue(dense_model, reward="sparse"))


# ----------------------------------------------------------------------- the objective
def test_plan_steps_scores_every_prefix() -> None:
    chain = np.array([[3.0, 4.0, 5.0]])
    to_goal = np.array([[20.0, 10.0, 2.0, 1.0]])
    np.testing.assert_allclose(plan_steps(chain, to_goal), [[20.0, 13.0, 9.0, 13.0]])


def test_direct_plan_wins_in_the_open(test_env, seen) -> None:
    """With no wall in the way no sub-goal can make the straight line shorter."""
    planner = oracle_planner(test_env, seen, max_segment_steps=50, seed=0, **SMALL_CEM)
    obs = {
        "observation": np.array([-3.0, 3.0]),
        "achieved_goal": np.array([-3.0, 3.0]),
        "desired_goal": np.array([3.0, 3.0]),
    }
    plan = planner.plan_by_steps(obs)
    assert len(plan.subgoals) == 0
    assert plan.reason.startswith("direct")
    assert plan.direct_steps == pytest.approx(24.0)


@pytest.mark.parametrize("planner_name", ["cem", "graph"])
def test_a_direct_plan_that_failed_from_here_gives_way_to_sub_goals(
    test_env, seen, planner_name
) -> None:
    """In the open the direct plan wins, until going straight failed from here: then a
    plan whose last segment starts away from the failure wins."""
    planner = oracle_planner(
        test_env, seen, planner=planner_name, max_segment_steps=50, seed=0, **SMALL_CEM
    )
    start, goal = np.array([-3.0, 3.0]), np.array([3.0, 3.0])
    obs = {"observation": start, "achieved_goal": start, "desired_goal": goal}
    failures = [(start, goal)]  # a radius of FAILED_REGION_FRACTION x 6 round both
    plan = planner.plan_by_steps(obs, failures=failures)
    assert len(plan.subgoals) >= 1
    chain = np.vstack([start, plan.subgoals, goal])
    assert not repeats_failure(failures, chain[:-1], chain[1:]).any()


def test_subgoals_lead_round_the_wall_and_solve_the_test_task(test_env, seen) -> None:
    planner = oracle_planner(test_env, seen, is_valid=geometry.is_valid_state, seed=0)
    for seed in range(3):
        obs, _ = test_env.reset(seed=seed)
        for step in range(100):
            action, _ = planner.predict(obs, episode_start=np.array([step == 0]))
            obs, _, _, _, info = test_env.step(action)
            if info["is_success"]:
                break
        assert info["is_success"], f"episode {seed} failed"
        plans = planner.episode_plans[0]
        assert 1 <= len(plans[0].subgoals) <= planner.max_subgoals
        straight = np.linalg.norm(plans[0].goal - plans[0].start) / geometry.MAX_STEP
        assert plans[0].direct_steps > 1.5 * straight  # going straight runs into the wall
        assert "sub-goals" in plans[0].reason
        oracle = geometry.min_steps(plans[0].start, plans[0].goal)
        assert step + 1 <= 1.6 * oracle


def test_cem_from_the_graphs_path_refines_it(test_env, seen) -> None:
    """``cem_start="graph"``: CEM's warm start is the graph's shortest path (thinned to
    ``max_subgoals`` with its last waypoint kept), which CEM scores, so its plan is never
    slower by the value than that path; and it solves the test task."""
    planner = oracle_planner(
        test_env, seen, cem_start="graph", is_valid=geometry.is_valid_state, seed=0, **SMALL_CEM
    )
    assert planner.graph is not None and planner._graph_start_std > 0
    obs, _ = test_env.reset(seed=0)
    one = {key: np.asarray(value, dtype=float) for key, value in obs.items()}
    direct = float(
        planner._steps(
            one["observation"][None], one["achieved_goal"][None], one["desired_goal"][None]
        )[0]
    )
    path = planner.graph.search(one, direct)[0]
    start = planner.graph_start(one, direct)
    if len(path) <= planner.max_subgoals:
        np.testing.assert_array_equal(start, path)
    else:
        assert len(start) == planner.max_subgoals
        np.testing.assert_array_equal(start[-1], path[-1])
    path_steps = planner.chain_steps(one, path).sum()
    plan = planner.plan_by_steps(one)
    assert plan.segment_steps.sum() <= path_steps + 1e-9
    for step in range(100):
        action, _ = planner.predict(obs, episode_start=np.array([step == 0]))
        obs, _, _, _, info = test_env.step(action)
        if info["is_success"]:
            break
    assert info["is_success"]


def test_graph_start_thins_a_long_path_keeping_its_last_waypoint(test_env, seen) -> None:
    planner = oracle_planner(test_env, seen, cem_start="graph", max_subgoals=2, **SMALL_CEM)
    chain = np.array([[float(i), 0.0] for i in range(5)])
    planner.graph.search = lambda observation, direct, cut=None: (chain, 0.0, "")
    np.testing.assert_array_equal(planner.graph_start({}, 0.0), chain[[2, 4]])


def test_reached_subgoal_replans(test_env, seen) -> None:
    # segments trusted for 25 steps: the oracle's run up to 20, none overruns its budget
    planner = oracle_planner(
        test_env,
        seen,
        is_valid=geometry.is_valid_state,
        max_segment_steps=25,
        seed=0,
        **SMALL_CEM,
    )
    obs, _ = test_env.reset(seed=0)
    for step in range(60):
        action, _ = planner.predict(obs, episode_start=np.array([step == 0]))
        obs, _, _, _, _ = test_env.step(action)
    plans = planner.episode_plans[0]
    assert len(plans) >= 2
    # Each replanning happened where the previous plan's first sub-goal was reached.
    for previous, plan in zip(plans, plans[1:]):
        if len(previous.subgoals):
            gap = np.linalg.norm(plan.start - previous.subgoals[0])
            assert gap <= planner.reach_steps * geometry.MAX_STEP + 1e-6


def test_budget_overrun_replans(test_env, seen) -> None:
    """A policy that never moves overruns every segment's budget: the plan is redone."""

    class Frozen(GreedyController):
        def predict(self, obs, state=None, episode_start=None, deterministic=False):
            return np.zeros_like(obs["desired_goal"], dtype=np.float32), state

    planner = PlanningWrapper(
        Frozen(test_env),
        value_fn=oracle_steps_value(test_env),
        seen_states=seen,
        is_valid=geometry.is_valid_state,
        budget_factor=1.0,
        seed=0,
        **SMALL_CEM,
    )
    obs, _ = test_env.reset(seed=0)
    for step in range(40):
        planner.predict(obs, episode_start=np.array([step == 0]))
    plans = planner.episode_plans[0]
    assert len(plans) >= 2
    expected = plans[0].segment_steps[0]
    assert plans[1].step == planner._budget(expected)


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
    # a wider region (the wrapper's failed_region) rules out the farthest target too
    np.testing.assert_array_equal(
        repeats_failure(failures, sources, targets, fraction=1.2 * FAILED_REGION_FRACTION), True
    )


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
    planner = oracle_planner(test_env, seen, failed_region=0.25, **SMALL_CEM)
    failures = [(np.array([0.0, 0.0]), np.array([2.0, 0.0]))]
    targets = np.array([[2.4, 0.0], [2.6, 0.0]])  # within 0.5 (= 0.25 x 2) of the sub-goal
    np.testing.assert_array_equal(planner._repeats(failures, np.zeros((2, 2)), targets), [1, 0])
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="failed_region"):
            oracle_planner(test_env, seen, failed_region=bad)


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


def run_lied_to_episode(test_env, seen, planner_name: str, avoid_failed: bool):
    """One test-task episode of the greedy controller planned for with ``lying_steps``."""
    value = FunctionValue(
        lambda *args: -lying_steps(*args[:3]), test_env.observation_space, steps_fn=lying_steps
    )
    planner = PlanningWrapper(
        GreedyController(test_env),
        planner=planner_name,
        value_fn=value,
        seen_states=seen,
        is_valid=geometry.is_valid_state,
        avoid_failed=avoid_failed,
        max_segment_steps=25,  # the lie is a 25-step segment away from the start
        seed=0,
    )
    obs, _ = test_env.reset(seed=0)
    episode_start, done = True, False
    while not done:
        action, _ = planner.predict(obs, episode_start=np.array([episode_start]))
        obs, _, terminated, truncated, info = test_env.step(action)
        episode_start, done = False, terminated or truncated
    return planner.episode_plans[0], info["is_success"]


@pytest.mark.parametrize("planner_name", ["cem", "graph"])
def test_a_sub_goal_that_failed_is_not_tried_again_from_there(test_env, seen, planner_name) -> None:
    """A value that is wrong about one patch of sub-goals: the policy gets stuck on the
    way there; the planner then leaves the patch out of plans made near where it failed,
    and reaches the goal."""
    plans, success = run_lied_to_episode(test_env, seen, planner_name, avoid_failed=True)
    failed = plans[0].subgoals[0]
    assert in_lying_patch(failed)  # the lie is what the planner takes first
    # the segment began at the episode's start and got stuck where the plan was redone
    failures = [(plans[0].start, failed), (plans[1].start, failed)]
    for plan in plans[1:]:
        chain = np.vstack([plan.start, plan.subgoals])
        assert not repeats_failure(failures, chain[:-1], chain[1:]).any()
    assert success


def test_without_avoid_failed_the_graph_retries_the_failed_sub_goal(test_env, seen) -> None:
    """The same episode with ``avoid_failed=False``: the (deterministic) graph keeps
    sending the policy into the wall."""
    plans, success = run_lied_to_episode(test_env, seen, "graph", avoid_failed=False)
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

    value = FunctionValue(lambda *args: -steps(*args[:3]), test_env.observation_space, steps)
    planner = PlanningWrapper(GreedyController(test_env), value_fn=value, seen_states=seen)
    goal = np.array([0.0, -1.0])

    def target_from(point: np.ndarray, failures: list) -> np.ndarray:
        state = _EnvPlanState(goal=goal, subgoals=np.array([corner, beyond]), steps_left=5)
        state.segment_start, state.failures = point, failures
        observation = {"observation": point, "achieved_goal": point, "desired_goal": goal}
        return planner._pursuit_by_steps(state, observation, planned=True)[0]

    failed_here = [(here, beyond)]
    np.testing.assert_array_equal(target_from(here, []), beyond)  # the lie passes it
    np.testing.assert_array_equal(target_from(here, failed_here), corner)
    elsewhere = here + [0.0, 0.05]  # still the lie, within the failure's region
    np.testing.assert_array_equal(target_from(elsewhere, failed_here), corner)
    with_failure_far = [(np.array([3.0, 3.0]), beyond)]
    np.testing.assert_array_equal(target_from(here, with_failure_far), beyond)


def test_going_straight_counts_as_failed_only_if_it_got_nowhere(test_env, seen) -> None:
    """A direct segment over its budget is recorded as a failure only while the value
    still expects more than ``STUCK_FRACTION`` of its planned steps (a slow policy that
    is getting there keeps its direct plan)."""
    planner = PlanningWrapper(
        GreedyController(test_env),
        value_fn=FunctionValue(
            lambda *args: -straight(*args[:3]), test_env.observation_space, steps_fn=straight
        ),
        seen_states=seen,
        seed=0,
        **SMALL_CEM,
    )
    start, goal = np.array([-3.0, 3.0]), np.array([2.0, 3.0])  # 20 steps in the open

    def failures_after_overrun(at: np.ndarray) -> list:
        state = _EnvPlanState(goal=goal, subgoals=np.empty((0, 2)), steps_left=0)
        state.segment_start, state.segment_steps = start, 20.0
        observation = {"observation": at, "achieved_goal": at, "desired_goal": goal}
        planner._pursuit_by_steps(state, observation, planned=False)
        return state.failures

    assert STUCK_FRACTION == 0.5
    assert failures_after_overrun(np.array([0.5, 3.0])) == []  # 6 steps left of 20
    stuck = failures_after_overrun(np.array([-1.0, 3.0]))  # 12 steps left of 20
    assert [target.tolist() for _, target in stuck] == [goal.tolist()] * 2


class HorizonRecorder(FunctionValue):
    """The straight-line value with a longest horizon, recording what the policy is told."""

    max_horizon = 26

    def __init__(self, observation_space) -> None:
        super().__init__(lambda *args: -straight(*args[:3]), observation_space, steps_fn=straight)
        self.told: list[int] = []

    def policy_observation(self, observation, goals, steps_left):
        self.told.append(int(steps_left[0]))
        return super().policy_observation(observation, goals, steps_left)


@pytest.mark.parametrize("policy_horizon", ["estimate", "budget", None])
def test_policy_horizon_is_the_estimate_or_the_budget_left(
    test_env, seen, policy_horizon: str | None
) -> None:
    """``"estimate"`` tells the value's steps to the target at every step; ``"budget"``
    (the default) the segment's budget, counting down by one per step; both capped at
    the horizon."""
    value = HorizonRecorder(test_env.observation_space)
    planner = PlanningWrapper(
        GreedyController(test_env),
        value_fn=value,
        seen_states=seen,
        policy_horizon=policy_horizon,
        seed=0,
        **SMALL_CEM,
    )
    assert planner.policy_horizon == (policy_horizon or "budget")
    start, goal = np.array([-3.0, 3.0]), np.array([2.0, 3.0])  # 20 steps in the open
    obs = {"observation": start, "achieved_goal": start, "desired_goal": goal}
    for step in range(5):
        planner.predict(obs, episode_start=np.array([step == 0]))  # standing still
    (plan,) = planner.episode_plans[0]
    assert len(plan.subgoals) == 0 and plan.segment_steps[0] == pytest.approx(20.0)
    if policy_horizon == "estimate":
        assert value.told == [20] * 5
    else:
        budget = planner._budget(20.0)  # 1.5 * 20 + 1 = 31, over the horizon of 26
        assert budget == 31
        assert value.told == [26, 26, 26, 26, 26]
        planner._envs[0].steps_left = 3
        planner.predict(obs)
        planner.predict(obs)
        assert value.told[-2:] == [3, 2]


def test_defaults_follow_the_time_limit_and_horizon() -> None:
    env = make_vec_env(TRAIN_ID, n_envs=1)
    model = TDM(
        "MultiInputPolicy", env, max_tau=25, policy_kwargs=dict(SMALL_NET), buffer_size=1000
    )
    planner = PlanningWrapper(model, **SMALL_CEM)
    assert planner.max_segment_steps == 26 and planner.episode_steps == 100
    assert planner.max_subgoals == 3  # ceil(100 / 26) - 1
    long = PlanningWrapper(model, episode_steps=300, **SMALL_CEM)
    assert long.max_subgoals == 11
    short_tdm = TDM(
        "MultiInputPolicy", env, max_tau=99, policy_kwargs=dict(SMALL_NET), buffer_size=1000
    )
    assert PlanningWrapper(short_tdm, **SMALL_CEM).max_subgoals == 1


@pytest.mark.parametrize(
    "kwargs", [dict(planner="cem"), dict(planner="graph"), dict(cem_start="graph")]
)
def test_evaluate_policy_runs_on_every_planner(kwargs: dict, seen) -> None:
    env = make_vec_env(TRAIN_ID, n_envs=1)
    model = small_tdm(env, seed=0)
    model.learn(300)
    venv = make_vec_env(TEST_ID, n_envs=2, seed=0)
    planner = PlanningWrapper(
        model, seen_states=seen, n_graph_nodes=40, seed=0, **SMALL_CEM, **kwargs
    )
    rewards, lengths = evaluate_policy(
        planner, venv, n_eval_episodes=2, return_episode_rewards=True
    )
    assert lengths == [100, 100]
    assert planner.stats.plans >= 2
    assert 0 <= planner.stats.value_seconds <= planner.stats.seconds


def test_reach_rule_defaults_to_stopped_for_a_graph_on_a_value_without_horizon(seen) -> None:
    env = make_vec_env(TRAIN_ID, n_envs=1, env_kwargs=dict(reward_type="sparse"))
    her = TD3(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        policy_kwargs=dict(SMALL_NET),
        seed=0,
    )
    graph = PlanningWrapper(her, planner="graph", seen_states=seen, n_graph_nodes=40, seed=0)
    assert graph.reach_rule == "stopped"
    assert graph.graph.waypoint_steps == graph.reach_steps == 2.0  # walked past the value
    cem = PlanningWrapper(her, seen_states=seen, **SMALL_CEM)
    assert cem.reach_rule == "value"
    assert cem.max_segment_steps == SEGMENT_STEPS_WITHOUT_HORIZON == 12
    assert cem.max_subgoals == 8  # ceil(100 / 12) - 1
    tdm = small_tdm(env, seed=0)
    tdm_graph = PlanningWrapper(tdm, planner="graph", seen_states=seen, n_graph_nodes=40)
    assert tdm_graph.reach_rule == "value"  # TDM's value counts single steps
    assert tdm_graph.graph.waypoint_steps == 0.0
    given = PlanningWrapper(her, planner="graph", seen_states=seen, reach_rule="value")
    assert given.reach_rule == "value" and given.graph.waypoint_steps == 0.0
    charged = PlanningWrapper(her, planner="graph", seen_states=seen, waypoint_steps=4.0)
    assert charged.graph.waypoint_steps == 4.0


def test_replay_buffer_gives_the_seen_states() -> None:
    env = make_vec_env(TRAIN_ID, n_envs=1, seed=0)
    model = small_tdm(env, seed=0)
    model.learn(250)
    planner = PlanningWrapper(model, **SMALL_CEM)
    assert planner.support is not None
    stored = model.replay_buffer.observations["achieved_goal"][: model.replay_buffer.pos, 0]
    assert planner.support(stored).all()


def test_no_seen_states_warns(test_env) -> None:
    model = TDM(
        "MultiInputPolicy", gym.make(TRAIN_ID), policy_kwargs=dict(SMALL_NET), buffer_size=1000
    )
    with pytest.warns(UserWarning, match="no filled replay buffer"):
        planner = PlanningWrapper(model, **SMALL_CEM)
    assert planner.support is None
    with pytest.raises(ValueError, match="replay buffer"):
        PlanningWrapper(model, planner="graph")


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


def test_cem_sub_goals_are_seen_states(test_env, seen) -> None:
    """With ``snap_to_seen`` CEM's sub-goals are moved onto seen states (none a hair
    inside a wall); without it (the default) they are only near them."""
    obs, _ = test_env.reset(seed=0)
    assert not oracle_planner(test_env, seen).snap_to_seen
    for snap in (True, False):
        planner = oracle_planner(test_env, seen, snap_to_seen=snap, seed=0, **SMALL_CEM)
        plan = planner.plan_by_steps(obs)
        assert len(plan.subgoals) >= 1
        on_seen = (plan.subgoals[:, None] == planner.support.goals[None]).all(-1).any(-1)
        assert on_seen.all() == snap
        if snap:
            assert geometry.is_valid_state(plan.subgoals).all()
    with pytest.raises(ValueError, match="snap_to_seen"):  # no replay buffer, no seen states
        PlanningWrapper(
            GreedyController(test_env), value_fn=oracle_steps_value(test_env), snap_to_seen=True
        )
    with pytest.raises(ValueError, match="planner='cem'"):
        oracle_planner(test_env, seen, planner="graph", snap_to_seen=True)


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
        value = FunctionValue(lambda o, a, d, h: -shortcut(o, a, d), test_env.observation_space)
        value.steps_fn, value.steps_unavailable = shortcut, None
        return PlanningWrapper(
            GreedyController(test_env),
            value_fn=value,
            seen_states=seen,
            keep_near_seen=keep_near_seen,
            max_segment_steps=50,
            seed=0,
            **SMALL_CEM,
        )

    obs = test_env.reset(seed=0)[0]
    lured = planner(keep_near_seen=False).plan_by_steps(obs)
    assert len(lured.subgoals) and not geometry.is_valid_state(lured.subgoals).all()
    kept = planner(keep_near_seen=True)
    plan = kept.plan_by_steps(obs)
    # Every sub-goal lies within the radius of a seen state: at most that deep in a wall.
    offsets = plan.subgoals[:, None] - seen["achieved_goal"][None]
    assert (np.linalg.norm(offsets, axis=-1).min(axis=1) <= kept.support.radius + 1e-6).all()
    assert kept.support.radius < 0.2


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

    value = FunctionValue(lambda *args: -steps(*args[:3]), test_env.observation_space, steps)
    goal = np.array([0.0, -1.0])

    def target_from(planner: PlanningWrapper, point: np.ndarray, came_from: np.ndarray, pursued):
        state = _EnvPlanState(goal=goal, subgoals=np.array([corner, beyond]), steps_left=5)
        state.segment_start, state.last_achieved = point, came_from
        state.last_target = corner if pursued else None
        observation = {"observation": point, "achieved_goal": point, "desired_goal": goal}
        return planner._pursuit_by_steps(state, observation, planned=True)[0]

    by_value = PlanningWrapper(GreedyController(test_env), value_fn=value, seen_states=seen)
    stopped = PlanningWrapper(
        GreedyController(test_env),
        value_fn=value,
        seen_states=seen,
        reach_rule="stopped",
    )
    assert by_value.reach_rule == "value"  # the default here: CEM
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


def threshold_planner(env: gym.Env, seen: dict, **kwargs) -> PlanningWrapper:
    value = FunctionValue(
        lambda *args: -threshold_steps(*args[:3]), env.observation_space, threshold_steps
    )
    return PlanningWrapper(
        GreedyController(env), value_fn=value, seen_states=seen, reach_rule="stopped", **kwargs
    )


def test_lead_aims_just_past_a_near_sub_goal_on_the_ray_through_it(test_env, seen) -> None:
    assert threshold_planner(test_env, seen).lead_distance == 0.0  # no reward radius known
    planner = threshold_planner(test_env, seen, lead_distance=1.2)
    here = np.array([2.0, 2.0])
    np.testing.assert_allclose(planner.lead(here, np.array([2.5, 2.0])), [3.2, 2.0])
    np.testing.assert_array_equal(planner.lead(here, np.array([2.0, 0.5])), [2.0, 0.5])  # far
    np.testing.assert_array_equal(planner.lead(here, here), here)
    # a direction, not a sub-goal: not clipped to the goal bounds, not checked for validity
    walled = threshold_planner(test_env, seen, lead_distance=1.2, is_valid=lambda p: p[..., 0] < 3)
    end = np.array([geometry.ARENA_HIGH, 2.0])
    np.testing.assert_allclose(walled.lead(end - [0.5, 0.0], end - [0.4, 0.0]), end + [0.7, 0])


def closest_approach_to_held_subgoal(planner: PlanningWrapper) -> float:
    """Walks a policy that stands still once its target is within the reward's
    threshold (what a sparse-reward HER policy learns) from 2.0 before a sub-goal on to
    the goal behind it, and returns how near it came to the sub-goal before passing it."""
    position, subgoal, goal = np.array([-1.0, 3.0]), np.array([1.0, 3.0]), np.array([1.0, 0.0])
    state = _EnvPlanState(goal=goal, subgoals=np.array([subgoal, goal]), steps_left=100)
    state.segment_start, closest = position, np.inf
    for _ in range(40):
        closest = min(closest, float(np.linalg.norm(position - subgoal)))
        observation = {"observation": position, "achieved_goal": position, "desired_goal": goal}
        aim = planner._pursuit_by_steps(state, observation, planned=True)[0]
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
    led = threshold_planner(test_env, seen, lead_distance=1.2)
    assert closest_approach_to_held_subgoal(led) <= geometry.MAX_STEP
    unled = threshold_planner(test_env, seen)
    assert closest_approach_to_held_subgoal(unled) == pytest.approx(1.0)


# -------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(objective="fastest"), "objective"),
        (dict(planner="rrt"), "planner"),
        (dict(planner="graph", objective="value"), "plans by steps"),
        (dict(max_subgoals=0), "max_subgoals"),
        (dict(max_subgoals=float("nan")), "max_subgoals"),
        (dict(max_subgoals=2.5), "max_subgoals"),
        (dict(max_segment_steps=0), "max_segment_steps"),
        (dict(reach_steps=0.5), "reach_steps"),
        (dict(reach_rule="sometimes"), "reach_rule"),
        (dict(waypoint_steps=1.0), "planner='graph'"),
        (dict(planner="graph", waypoint_steps=-1.0), "waypoint_steps"),
        (dict(lead_distance=1.0), "lead_distance aims"),
        (dict(cem_start="graph", objective="value"), "cem_start='graph'"),
        (dict(planner="graph", lead_distance=-1.0), "lead_distance must"),
        (dict(planner="graph", lead_distance=np.inf), "lead_distance must"),
        (dict(planner="graph", lead_distance=np.nan), "lead_distance must"),
        (dict(budget_factor=0.5), "budget_factor"),
        (dict(prior_weight=0.1), "prior_weight"),
        (dict(policy_horizon="remaining"), "policy_horizon"),
        (dict(objective="value", policy_horizon="budget"), "policy_horizon belongs"),
    ],
)
def test_bad_parameters(test_env, seen, kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        oracle_planner(test_env, seen, **kwargs)


def test_no_valid_subgoal_plans_direct(test_env, seen) -> None:
    planner = oracle_planner(
        test_env, seen, is_valid=lambda p: np.zeros(p.shape[:-1], dtype=bool), **SMALL_CEM
    )
    obs = test_env.reset(seed=0)[0]
    plan = planner.plan_by_steps(obs)
    assert len(plan.subgoals) == 0
    assert plan.reason == "direct: CEM found no candidate with valid sub-goals"
    # going straight failed from here before: still the fallback, and the reason says so
    failed = planner.plan_by_steps(obs, failures=[(obs["achieved_goal"], obs["desired_goal"])])
    assert len(failed.subgoals) == 0
    assert failed.reason.endswith(
        "(going straight failed from here before; no plan avoids the failures)"
    )


def test_function_value_without_steps_is_refused(test_env) -> None:
    with pytest.raises(ValueError, match="no steps_fn"):
        PlanningWrapper(GreedyController(test_env), value_fn=lambda o, a, d, h: -np.ones(len(o)))


def test_nan_steps_raise(test_env, seen) -> None:
    broken = FunctionValue(
        lambda o, a, d, h: np.zeros(len(o)),
        test_env.observation_space,
        steps_fn=lambda o, a, d: np.full(len(o), np.nan),
    )
    planner = PlanningWrapper(GreedyController(test_env), value_fn=broken, seen_states=seen)
    with pytest.raises(FloatingPointError, match="NaN"):
        planner.predict(test_env.reset(seed=0)[0])


def test_steps_of_wrong_shape_raise(test_env, seen) -> None:
    broken = FunctionValue(
        lambda o, a, d, h: np.zeros(len(o)),
        test_env.observation_space,
        steps_fn=lambda o, a, d: np.ones(3),
    )
    planner = PlanningWrapper(GreedyController(test_env), value_fn=broken, seen_states=seen)
    with pytest.raises(ValueError, match="steps have shape"):
        planner.predict(test_env.reset(seed=0)[0])
