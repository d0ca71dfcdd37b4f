"""PlanningWrapper with the paper's planner (``PaperCEM``: Eq. 3, fixed segments): sub-goals
from an oracle value, per-env state, SB3 interface, bad input."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from planning_helpers import GreedyController
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from gym_ptp import geometry
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.planning import (
    FunctionValue,
    HerValue,
    PaperCEM,
    PlanningWrapper,
    PriorStart,
    ScheduleFollower,
    SeenStart,
    SubgoalSpace,
    TDMValue,
    make_value_adapter,
    planning_objective,
    steps_needed,
)
from sb3_ptp.tdm import TDM

TEST_ID = "ptp/PointmassUWall-Test-v0"
TRAIN_ID = "ptp/PointmassUWall-v0"
SMALL_CEM = dict(population_size=100, n_iterations=3)


def paper_planner(
    model,
    value=None,
    is_valid=None,
    project=None,
    cem=None,
    follower=None,
    seed=None,
    **planner_kwargs,
) -> PlanningWrapper:
    """The wrapper with the paper's planner and schedule (:class:`PaperCEM`)."""
    return PlanningWrapper(
        model,
        planner=PaperCEM(cem_kwargs=cem, **planner_kwargs),
        space=SubgoalSpace(is_valid=is_valid, project=project),
        follower=follower,
        value=value,
        seed=seed,
    )


def first_plan(planner: PlanningWrapper, obs: dict):
    """The plan a new episode starts with from ``obs``."""
    return planner.planner.plan(obs, None, 0, None)


def oracle_value(observation, achieved_goal, desired_goal, horizon):
    """The greedy controller's value from the shortest-path oracle: minus the distance it
    cannot cover in ``horizon`` steps, minus twice the detour the walls force on it."""
    values = np.full(len(achieved_goal), -100.0)
    valid = geometry.is_valid_state(achieved_goal) & geometry.is_valid_state(desired_goal)
    start, goal = achieved_goal[valid], desired_goal[valid]
    distance = geometry.geodesic_distance(start, goal)
    detour = distance - np.linalg.norm(start - goal, axis=-1)
    values[valid] = -np.maximum(0.0, distance - geometry.MAX_STEP * horizon) - 2.0 * detour
    return values


def run_episode(policy, env: gym.Env, seed: int, planner: PlanningWrapper | None = None):
    obs, _ = env.reset(seed=seed)
    path = [obs["achieved_goal"]]
    for step in range(100):
        if planner is None:
            action, _ = policy.predict(obs)
        else:
            action, _ = planner.predict(obs, episode_start=np.array([step == 0]))
        obs, _, _, _, info = env.step(action)
        path.append(obs["achieved_goal"])
    return bool(info["is_success"]), np.array(path)


@pytest.fixture(scope="module")
def test_env():
    env = gym.make(TEST_ID)
    yield env
    env.close()


@pytest.fixture(scope="module")
def tdm():
    env = gym.make(TRAIN_ID)
    return TDM("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[32, 32]), seed=0)


def test_planning_objective() -> None:
    values = np.array([[-1.0, -2.0, 0.0], [-0.5, -0.5, -0.5]])
    np.testing.assert_allclose(planning_objective(values), [-3.0, -1.5])
    np.testing.assert_allclose(planning_objective(values, "min"), [-2.0, -0.5])
    subgoals = np.array([[[1.0, 0.0], [0.0, 2.0]], [[0.0, 0.0], [0.0, 0.0]]])
    np.testing.assert_allclose(
        planning_objective(values, subgoals=subgoals, prior_weight=0.1), [-3.25, -1.5]
    )
    with pytest.raises(ValueError, match="aggregate"):
        planning_objective(values, "max")


def test_subgoals_go_round_the_wall_and_solve_the_test_task(test_env, tmp_path: Path) -> None:
    controller = GreedyController(test_env)
    planner = paper_planner(
        controller, value=oracle_value, is_valid=geometry.is_valid_state, seed=0
    )
    for seed in range(3):
        solved_alone, _ = run_episode(controller, test_env, seed)
        assert not solved_alone, "the test task should need planning"
        solved, path = run_episode(controller, test_env, seed, planner)
        assert solved
        plans = planner.episode_plans[0]
        assert [plan.step for plan in plans] == [0, 25, 50, 75]
        assert [len(plan.subgoals) for plan in plans] == [3, 2, 1, 0]
        first = plans[0]
        chain = np.vstack([first.start, first.subgoals, first.goal])
        # Every leg is free of walls, so the chain leaves the U and goes round an arm.
        assert geometry.segments_free(chain[:-1], chain[1:]).all()
        assert first.subgoals[:, 1].min() < -3.0
        assert (first.segment_values > -0.5).all()
    from sb3_ptp.planning.plotting import plot_pointmass_plan

    picture = tmp_path / "plan.png"
    plot_pointmass_plan(path, plans, filename=picture, title="oracle")
    assert picture.stat().st_size > 1000


def test_worst_segment_variant_solves(test_env) -> None:
    controller = GreedyController(test_env)
    planner = paper_planner(
        controller,
        value=oracle_value,
        aggregate="min",
        is_valid=geometry.is_valid_state,
        seed=1,
    )
    assert run_episode(controller, test_env, 0, planner)[0]


def test_replanning_is_warm_started(test_env) -> None:
    """With one CEM iteration of one candidate, a replan returns the warm start."""
    controller = GreedyController(test_env)
    planner = paper_planner(
        controller,
        value=oracle_value,
        cem=dict(population_size=2, n_iterations=1),
        start=PriorStart(std=1e-9),
        seed=0,
    )
    obs, _ = test_env.reset(seed=0)
    for step in range(26):
        action, _ = planner.predict(obs, episode_start=np.array([step == 0]))
        obs = test_env.step(action)[0]
    first, second = planner.episode_plans[0]
    np.testing.assert_allclose(second.subgoals, first.subgoals[1:], atol=1e-6)


def test_validity_rejection_never_returns_invalid_subgoals(test_env) -> None:
    """A value that pulls sub-goals into the wall still yields valid sub-goals."""
    inside_wall = np.array([0.0, 1.0])

    def into_the_wall(observation, achieved_goal, desired_goal, horizon):
        return -np.linalg.norm(desired_goal - inside_wall, axis=-1)

    planner = paper_planner(
        GreedyController(test_env),
        value=into_the_wall,
        is_valid=geometry.is_valid_state,
        seed=0,
        cem=SMALL_CEM,
    )
    for seed in range(5):
        obs, _ = test_env.reset(seed=seed)
        plan = first_plan(planner, obs)
        assert geometry.is_valid_state(plan.subgoals).all()
        assert np.linalg.norm(plan.subgoals - inside_wall, axis=-1).min() < 1.5


def test_projection_is_applied(test_env) -> None:
    def to_grid(points):
        return np.round(points)

    planner = paper_planner(
        GreedyController(test_env), value=oracle_value, project=to_grid, seed=0, cem=SMALL_CEM
    )
    plan = first_plan(planner, test_env.reset(seed=0)[0])
    np.testing.assert_array_equal(plan.subgoals, np.round(plan.subgoals))


def test_per_env_state_is_independent() -> None:
    venv = make_vec_env(TEST_ID, n_envs=3, seed=0)
    controller = GreedyController(venv)
    planner = paper_planner(controller, value=oracle_value, segment_steps=5, cem=SMALL_CEM)
    obs = venv.reset()
    starts = np.ones(3, dtype=bool)
    for step in range(12):
        if step == 3:
            starts[1] = True  # env 1 starts an episode late
        planner.predict(obs, episode_start=starts)
        starts[:] = False
        obs = venv.step(controller.predict(obs)[0])[0]
    steps = [[plan.step for plan in plans] for plans in planner.episode_plans]
    assert steps == [[0, 5, 10], [0, 5], [0, 5, 10]]
    assert len(planner.last_episode_plans[1]) == 1
    for i, plans in enumerate(planner.episode_plans):
        np.testing.assert_allclose(plans[-1].goal, obs["desired_goal"][i])


def test_evaluate_policy_runs(tdm) -> None:
    venv = make_vec_env(TEST_ID, n_envs=2, seed=0)
    planner = paper_planner(tdm, cem=SMALL_CEM)
    rewards, lengths = evaluate_policy(
        planner, venv, n_eval_episodes=2, return_episode_rewards=True
    )
    assert lengths == [100, 100]
    assert all(len(plans) == 4 for plans in planner.episode_plans)


def test_single_observation_is_accepted(test_env) -> None:
    planner = paper_planner(GreedyController(test_env), value=oracle_value, cem=SMALL_CEM)
    action, state = planner.predict(test_env.reset(seed=0)[0])
    assert action.shape == (2,) and state is None


def test_tdm_adapter_gives_tau(tdm) -> None:
    adapter = make_value_adapter(tdm)
    assert isinstance(adapter, TDMValue)
    keys = ("observation", "achieved_goal", "desired_goal")
    obs = {key: np.zeros((2, 2), np.float32) for key in keys}
    policy_obs = adapter.policy_observation(obs, np.ones((2, 2)), np.array([25, 1]))
    np.testing.assert_array_equal(policy_obs["tau"], [[24.0], [0.0]])
    np.testing.assert_array_equal(policy_obs["desired_goal"], np.ones((2, 2)))
    values = adapter.values(np.zeros((5, 2)), np.zeros((5, 2)), np.ones((5, 2)), 25)
    assert values.shape == (5,) and np.isfinite(values).all()
    with pytest.raises(ValueError, match="max_tau"):
        paper_planner(tdm, segment_steps=27)


@pytest.mark.parametrize("algo", [TD3, SAC])
def test_her_adapter(algo) -> None:
    env = gym.make(TRAIN_ID)
    model = algo("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[16]), seed=0)
    adapter = make_value_adapter(model)
    assert isinstance(adapter, HerValue)
    values = adapter.values(np.zeros((4, 2)), np.zeros((4, 2)), np.ones((4, 2)), 25)
    assert values.shape == (4,) and np.isfinite(values).all()
    plan = first_plan(paper_planner(model, cem=SMALL_CEM), env.reset(seed=0)[0])
    assert plan.subgoals.shape == (3, 2)


def test_unsupported_model_raises(test_env) -> None:
    with pytest.raises(TypeError, match="TDM"):
        make_value_adapter(GreedyController(test_env))
    with pytest.raises(TypeError, match="TDM"):
        paper_planner(GreedyController(test_env))


def test_model_without_goal_space_raises(test_env) -> None:
    controller = GreedyController(test_env)
    controller.observation_space = spaces.Box(-1, 1, (2,))
    with pytest.raises(TypeError, match="goal-conditioned"):
        paper_planner(controller, value=oracle_value)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n_segments=0), "n_segments"),
        (dict(n_segments=float("nan")), "n_segments"),
        (dict(segment_steps="25"), "segment_steps"),
        (dict(segment_steps=0), "segment_steps"),
        (dict(aggregate="mean"), "aggregate"),
        (dict(value=3), "value must be a ValueAdapter"),
        (dict(start=SeenStart()), "SeenStart draws CEM's first sub-goals from seen states"),
        (dict(start=PriorStart(std=np.ones(16))), "std has 16 values for goals of 2 dim"),
        (dict(start=PriorStart(mean=np.zeros(3))), "mean has 3 values for goals of 2 dim"),
        (dict(start=PriorStart(mean=np.zeros((2, 2)))), "mean has 4 values"),
    ],
)
def test_bad_parameters(test_env, kwargs: dict, match: str) -> None:
    kwargs.setdefault("value", oracle_value)
    with pytest.raises((ValueError, TypeError), match=match):
        paper_planner(GreedyController(test_env), **kwargs)


def test_bad_preset_names_the_presets(test_env) -> None:
    with pytest.raises(ValueError, match=r"planner must be one of \['cem', 'graph', 'paper'\]"):
        PlanningWrapper(GreedyController(test_env), planner="papr", value=oracle_value)
    with pytest.raises(ValueError, match=r"unknown planner argument\(s\) \['n_segmnts'\]"):
        PlanningWrapper(
            GreedyController(test_env),
            planner={"name": "paper", "n_segmnts": 3},
            value=oracle_value,
        )


def test_goal_of_wrong_shape_raises(test_env) -> None:
    planner = paper_planner(GreedyController(test_env), value=oracle_value, cem=SMALL_CEM)
    obs = test_env.reset(seed=0)[0]
    with pytest.raises(ValueError, match="desired_goal must have shape"):
        planner.predict({**obs, "desired_goal": np.zeros(3)})
    with pytest.raises(ValueError, match="dict with keys"):
        planner.predict(obs["observation"])


def test_projection_of_wrong_shape_raises(test_env) -> None:
    planner = paper_planner(
        GreedyController(test_env),
        value=oracle_value,
        project=lambda x: x[:, :1],
        cem=SMALL_CEM,
    )
    with pytest.raises(ValueError, match="project must map"):
        first_plan(planner, test_env.reset(seed=0)[0])


def test_nan_value_raises(test_env) -> None:
    def broken(observation, achieved_goal, desired_goal, horizon):
        return np.full(len(observation), np.nan)

    planner = paper_planner(GreedyController(test_env), value=broken, cem=SMALL_CEM)
    with pytest.raises(FloatingPointError, match="NaN"):
        planner.predict(test_env.reset(seed=0)[0])
    # A projection producing NaN is caught before the policy sees it.
    planner = paper_planner(
        GreedyController(test_env),
        value=FunctionValue(lambda o, a, d, h: np.zeros(len(o)), test_env.observation_space),
        project=lambda x: np.full_like(x, np.nan),
        cem=SMALL_CEM,
    )
    with pytest.raises(FloatingPointError, match="NaN"):
        planner.predict(test_env.reset(seed=0)[0])


def test_new_goal_starts_a_new_plan_without_episode_start() -> None:
    """Loops that never pass ``episode_start`` (``evaluate_goal_policy``) still replan
    from scratch for every episode, detected by the new goal."""
    from sb3_ptp.common.evaluation import evaluate_goal_policy

    venv = make_vec_env(TEST_ID, n_envs=2, seed=0)
    planner = paper_planner(
        GreedyController(venv),
        value=oracle_value,
        is_valid=geometry.is_valid_state,
        cem=dict(population_size=500),
        seed=0,
    )
    result = evaluate_goal_policy(planner, venv, n_episodes=4, seed=0)
    assert result["success_rate"] == 1.0
    for plans in planner.last_episode_plans:
        assert [plan.step for plan in plans] == [0, 25, 50, 75]


def test_steps_needed() -> None:
    values = np.array([-3.0, -2.0, -1.05, -1.0, -1.0])
    assert steps_needed(values, 0.0) == 4
    assert steps_needed(values, 0.1) == 3
    assert steps_needed(values, 5.0) == 1
    assert steps_needed(np.zeros(1), 0.0) == 1


def test_adaptive_horizon_goes_straight_to_each_subgoal(test_env) -> None:
    """With the oracle's value the controller is told the steps it needs (never more than
    the segment has left), segments end as their sub-goals are reached, and the episode
    is solved in fewer steps than four fixed segments take."""
    controller = GreedyController(test_env)
    told: list[tuple[np.ndarray, np.ndarray, int]] = []

    class Recorder(FunctionValue):
        def policy_observation(self, observation, goals, steps_left):
            told.append((observation["achieved_goal"][0], goals[0], int(steps_left[0])))
            return super().policy_observation(observation, goals, steps_left)

    recorder = Recorder(oracle_value, test_env.observation_space)
    recorder.tolerance = 0.0  # the value a shorter horizon may lose
    planner = paper_planner(
        controller,
        value=recorder,
        is_valid=geometry.is_valid_state,
        follower=ScheduleFollower(adaptive_horizon=True),
        seed=0,
    )
    obs, _ = test_env.reset(seed=0)
    shortest = geometry.shortest_path(obs["achieved_goal"], obs["desired_goal"])
    oracle_steps_to_success = (shortest.length - 1.0) / geometry.MAX_STEP
    solved, path = run_episode(controller, test_env, 0, planner)
    assert solved
    plans = planner.episode_plans[0]
    assert [len(plan.subgoals) for plan in plans] == [3, 2, 1, 0]
    assert plans[-1].step < 75, "segments should end when their sub-goal is reached"
    for plan, next_plan in zip(plans, plans[1:]):
        assert np.linalg.norm(next_plan.start - plan.subgoals[0]) <= geometry.MAX_STEP + 1e-6
    for position, target, steps in told:
        # The oracle's value says: the steps to cover the distance, less the tolerance
        # (0 here), and never more than the segment has left.
        distance = geometry.geodesic_distance(position[None], target[None])[0]
        assert 1 <= steps <= max(1, int(np.ceil(distance / geometry.MAX_STEP - 1e-9)))
    first_success = np.argmax(np.linalg.norm(path - plans[0].goal, axis=1) < 1.0)
    assert first_success < 1.3 * oracle_steps_to_success


def test_tdm_values_take_one_horizon_per_row(tdm) -> None:
    adapter = TDMValue(tdm)
    rng = np.random.default_rng(0)
    obs = rng.uniform(-3, 3, (5, 2))
    goals = rng.uniform(-3, 3, (5, 2))
    horizons = np.array([1, 3, 7, 20, 26])
    each = [
        adapter.values(obs[i : i + 1], obs[i : i + 1], goals[i : i + 1], h)[0]
        for i, h in enumerate(horizons)
    ]
    # float32 networks: a batch may sum in another order than single rows
    np.testing.assert_allclose(
        adapter.values(obs, obs, goals, horizons), each, rtol=1e-5, atol=1e-6
    )


def test_adaptive_horizon_needs_a_horizon(test_env) -> None:
    from stable_baselines3 import TD3

    model = TD3("MultiInputPolicy", test_env, policy_kwargs=dict(net_arch=[8]))
    with pytest.raises(ValueError, match="adaptive_horizon needs a value function"):
        paper_planner(model, follower=ScheduleFollower(adaptive_horizon=True))
    with pytest.raises(ValueError, match="FunctionValue has no tolerance"):
        paper_planner(
            GreedyController(test_env),
            value=oracle_value,
            follower=ScheduleFollower(adaptive_horizon=True),
        )


@pytest.mark.parametrize("adaptive", [False, True])
def test_value_of_wrong_shape_raises(test_env, adaptive: bool) -> None:
    """Both callers of the value function, CEM scoring (one horizon for all rows) and the
    adaptive horizon (one horizon per row), refuse a value that is not one per row."""

    def one_value_for_all(observation, achieved_goal, desired_goal, horizon):
        per_row_horizons = np.ndim(horizon) == 1
        return np.zeros(1 if per_row_horizons == adaptive else len(observation))

    value = FunctionValue(one_value_for_all, test_env.observation_space)
    value.tolerance = 0.0

    planner = paper_planner(
        GreedyController(test_env),
        value=value,
        follower=ScheduleFollower(adaptive_horizon=adaptive),
        cem=SMALL_CEM,
    )
    with pytest.raises(ValueError, match="the value function returned shape"):
        planner.predict(test_env.reset(seed=0)[0])


@pytest.mark.slow  # about 3 minutes: 20k env steps of TDM training
def test_trained_tdm_with_the_planner_solves_the_test_task() -> None:
    """The main job's recipe, measured: a TDM trained for 20k steps alone almost never
    reaches the goal behind the wall; with the paper's planning schedule it mostly does."""
    env = make_vec_env("ptp/PointmassUWall-v0", n_envs=1, seed=0)
    model = TDM("MultiInputPolicy", env, max_tau=25, seed=0)
    model.learn(20_000)
    test_env = make_vec_env("ptp/PointmassUWall-Test-v0", n_envs=1, seed=1000)
    alone = evaluate_goal_policy(model, test_env, 10, tau_mode="fixed", tau=25, seed=1000)
    planner = paper_planner(
        model, n_segments=4, segment_steps=25, is_valid=geometry.is_valid_state, seed=0
    )
    planned = evaluate_goal_policy(planner, test_env, 10, seed=1000)
    assert alone["success_rate"] <= 0.2, alone
    assert planned["success_rate"] >= 0.6, planned


def test_paper_cem_keeps_going_straight_among_its_candidates(test_env) -> None:
    """With V = minus the distance, no plan scores better than the straight line (its
    segments sum to the distance): the kept plan is the straight one, to rounding."""

    def minus_distance(observation, achieved_goal, desired_goal, horizon):
        return -np.linalg.norm(desired_goal - achieved_goal, axis=-1)

    planner = paper_planner(GreedyController(test_env), value=minus_distance, cem=SMALL_CEM)
    obs = {
        "observation": np.array([-3.0, -3.0]),
        "achieved_goal": np.array([-3.0, -3.0]),
        "desired_goal": np.array([3.0, -3.0]),
    }
    plan = first_plan(planner, obs)
    assert plan.objective == pytest.approx(-6.0, abs=1e-9)
    assert "straight line" in plan.reason
    np.testing.assert_allclose(plan.subgoals, [[-1.5, -3.0], [0.0, -3.0], [1.5, -3.0]])


@pytest.mark.parametrize("make_planner", ["paper", "cem"])
def test_last_episode_plans_after_a_single_evaluation_episode(tdm, make_planner: str) -> None:
    """``last_episode_plans`` holds an episode's plans as soon as it ends, so the README's
    ``planner.last_episode_plans[0][0]`` works after ``evaluate_policy`` of one episode."""
    venv = make_vec_env(TEST_ID, n_envs=1, seed=0)
    positions = geometry.sample_valid_states(np.random.default_rng(0), 500)
    seen = {"observation": positions, "achieved_goal": positions}
    planner = PlanningWrapper(
        tdm,
        planner={"name": make_planner, "cem_kwargs": SMALL_CEM},
        space=SubgoalSpace(seen_states=seen),
        seed=0,
    )
    evaluate_policy(planner, venv, n_eval_episodes=1)
    plans = planner.last_episode_plans[0]
    assert plans and plans[0].step == 0
    assert plans[0].subgoals.shape[1] == 2
