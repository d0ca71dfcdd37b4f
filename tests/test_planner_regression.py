"""The default planner around a small trained TDM: it must keep lifting the policy on the
pointmass test task, and give the same success with the env's coordinates scaled by 4.

The fixture (``tests/fixtures/planner_tdm.zip``, a TDM with ``max_tau=25`` and 128 x 128
networks trained for 40k env steps, and 3000 states and moves of its replay buffer) is
made by

    OMP_NUM_THREADS=1 .venv/bin/python scripts/make_planner_fixture.py

When it was made: the TDM alone 0%, the default planner 100% (two planner seeds).
"""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.planning import SubgoalSpace

FIXTURES = Path(__file__).parent / "fixtures"
TEST_ID = "ptp/PointmassUWall-Test-v0"
EPISODES = 20
SCALE = 4.0
GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")
#: the default planner's success floor, and the most the TDM alone may reach for it to be
#: well above (the fixture: 100% planned, 0% alone)
PLANNED_FLOOR = 0.8
ALONE_CEILING = 0.2


class ScaledCoordinates(gym.ObservationWrapper):
    """The same env with every position (observation and goals) multiplied by ``scale``."""

    def __init__(self, env: gym.Env, scale: float) -> None:
        super().__init__(env)
        self.scale = scale
        self.observation_space = spaces.Dict(
            {
                key: spaces.Box(space.low * scale, space.high * scale, dtype=space.dtype)
                for key, space in env.observation_space.spaces.items()
            }
        )

    def observation(self, observation: dict) -> dict:
        return {key: value * self.scale for key, value in observation.items()}


def scale_tdm(model: TDM, scale: float, observation_space: spaces.Dict) -> TDM:
    """``model`` turned into the same TDM in coordinates scaled by ``scale``: its networks
    read positions divided by ``scale`` and its critic's distances come out multiplied by
    it, so every action is unchanged and every value is ``scale`` times the original."""
    n_positions = 4  # observation and desired_goal lead the features
    with th.no_grad():
        for actor in (model.actor, model.actor_target):
            actor.layers[0].weight[:, :n_positions] /= scale
        for critic in (model.critic, model.critic_target):
            critic.q_nets.weights[0][:, :n_positions] /= scale
            critic.q_nets.weights[-1].mul_(scale)
            critic.q_nets.biases[-1].mul_(scale)
    model.observation_space = observation_space
    model.policy.observation_space = spaces.Dict(
        {**observation_space.spaces, "tau": model.policy.observation_space["tau"]}
    )
    return model


def load_fixture(env, scale: float = 1.0) -> tuple[TDM, dict[str, np.ndarray]]:
    model = TDM.load(FIXTURES / "planner_tdm.zip", device="cpu")
    seen = {key: value * scale for key, value in np.load(FIXTURES / "planner_tdm_seen.npz").items()}
    if scale != 1.0:
        model = scale_tdm(model, scale, env.observation_space)
    return model, seen


def default_planner(model: TDM, seen: dict) -> PlanningWrapper:
    return PlanningWrapper(model, space=SubgoalSpace(seen_states=seen), seed=0)


def planned_success(model: TDM, seen: dict, env) -> float:
    return evaluate_goal_policy(default_planner(model, seen), env, EPISODES, seed=1000)[
        "success_rate"
    ]


@pytest.fixture(scope="module")
def test_env():
    return make_vec_env(TEST_ID, n_envs=1, seed=1000)


@pytest.fixture(scope="module")
def scaled_env():
    return make_vec_env(
        TEST_ID,
        n_envs=1,
        seed=1000,
        wrapper_class=ScaledCoordinates,
        wrapper_kwargs=dict(scale=SCALE),
    )


@pytest.fixture(scope="module")
def planned(test_env) -> float:
    return planned_success(*load_fixture(test_env), test_env)


def test_default_planner_lifts_the_trained_tdm_on_the_test_task(test_env, planned) -> None:
    """The regression guard of the default planner (``PlanningWrapper(model)``, graph
    search by the TDM's step counts): 20 test episodes, far above the TDM alone."""
    model, _ = load_fixture(test_env)
    alone = evaluate_goal_policy(model, test_env, EPISODES, tau_mode="fixed", tau=25, seed=1000)
    assert alone["success_rate"] <= ALONE_CEILING, alone["success_rate"]
    assert planned >= PLANNED_FLOOR, planned


def test_scaled_coordinates_change_no_outcome(test_env, scaled_env, planned) -> None:
    """The same TDM and task with every coordinate times 4: the planner derives its
    tolerances, radii and spreads from the model and its seen states, so it succeeds as
    often (within one episode of 20, for float rounding)."""
    model, seen = load_fixture(scaled_env, SCALE)
    original, original_seen = load_fixture(test_env)
    # the scaled model is the same policy: same actions, values times SCALE
    obs = {key: original_seen[key][:8] for key in ("observation", "achieved_goal")}
    obs["desired_goal"] = obs["achieved_goal"][::-1].copy()
    obs["tau"] = np.full((8, 1), 10.0)
    scaled_obs = {key: value * (SCALE if key != "tau" else 1.0) for key, value in obs.items()}
    np.testing.assert_allclose(
        model.predict(scaled_obs, deterministic=True)[0],
        original.predict(obs, deterministic=True)[0],
        atol=1e-5,
    )
    # the tolerances derived from the seen moves scale with the coordinates
    scaled_value, value = (
        default_planner(model, seen).value,
        default_planner(*load_fixture(test_env)).value,
    )
    np.testing.assert_allclose(
        [scaled_value.tolerance, scaled_value.reach],
        [SCALE * value.tolerance, SCALE * value.reach],
        rtol=1e-4,
    )
    assert abs(planned_success(model, seen, scaled_env) - planned) <= 1 / EPISODES
