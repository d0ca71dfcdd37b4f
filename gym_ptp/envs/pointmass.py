"""Pointmass in a U-shaped wall (paper A.1): state and image goal environments.

The disc moves kinematically (``gym_ptp.geometry.move``) by at most 0.25 units a step.
``task="train"`` draws start and goal uniformly over all valid positions; ``task="test"``
is the long-horizon task: start inside the U, goal above the bar, so the agent must
leave through the open bottom and go round an arm. ``task="long"`` is a family of
long-horizon tasks for evaluation: start and goal uniform over valid positions, kept
when their shortest path is at least ``min_path_length`` long.
"""

from __future__ import annotations

from importlib import resources
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from gym_ptp import geometry
from gym_ptp.envs.common import (
    GOAL_KEYS,
    check_action,
    check_env_arguments,
    goal_distance,
    image_goal_observation,
    image_goal_space,
    point_distance,
    with_true_states,
)
from gym_ptp.envs.state_stamp import read_state, stamp_state

SUCCESS_DISTANCE = 1.0
LOOSE_SUCCESS_DISTANCE = 1.5
# Test task boxes (SPEC.md); the goal box [-4, 4] x [2, 4] is clipped to where the
# disc's centre can be.
TEST_START_LOW, TEST_START_HIGH = (-1.0, -0.5), (1.0, 0.0)
TEST_GOAL_LOW = (geometry.ARENA_LOW, 2.0)
TEST_GOAL_HIGH = (geometry.ARENA_HIGH, geometry.ARENA_HIGH)
VIEW_SIZE = 480
POINTMASS_TASKS = ("train", "test", "long")
#: shortest path of the "long" task family's pairs, at least (in arena units)
LONG_PATH_LENGTH = 8.0


class PointmassScene:
    """The MuJoCo scene that draws the arena: observation images and the larger view."""

    def __init__(self, image_size: int) -> None:
        import mujoco

        from gym_ptp.envs.rendering import OffscreenRenderer

        self._mujoco = mujoco
        xml = resources.files("gym_ptp").joinpath("assets/pointmass_uwall.xml").read_text()
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)  # places the static camera once
        self._point = self.model.body("point").mocapid[0]
        self._goal = self.model.body("goal").mocapid[0]
        self._observation_renderer = OffscreenRenderer(
            self.model, image_size, image_size, camera="top", hidden_groups=(2,)
        )
        self._view_renderer: OffscreenRenderer | None = None

    def _place(self, point: np.ndarray, goal: np.ndarray | None) -> None:
        self.data.mocap_pos[self._point, :2] = point
        if goal is not None:
            self.data.mocap_pos[self._goal, :2] = goal
        self._mujoco.mj_kinematics(self.model, self.data)

    def observation(self, point: np.ndarray) -> np.ndarray:
        """The observation image of the disc at ``point``, true state stamped in."""
        self._place(point, None)
        image = self._observation_renderer.render(self.data)
        return stamp_state(image, np.asarray(point, dtype=np.float32))

    def view(self, point: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """A larger picture with the goal drawn (for ``render_mode="rgb_array"``)."""
        if self._view_renderer is None:
            from gym_ptp.envs.rendering import OffscreenRenderer

            self._view_renderer = OffscreenRenderer(self.model, VIEW_SIZE, VIEW_SIZE, "top")
        self._place(point, goal)
        return self._view_renderer.render(self.data)

    def close(self) -> None:
        self._observation_renderer.close()
        if self._view_renderer is not None:
            self._view_renderer.close()


class PointmassUWallEnv(gym.Env):
    """Goal-conditioned pointmass with state observations (positions of the disc).

    :param task: ``"train"`` (start and goal uniform over valid positions), ``"test"``
        (the long-horizon task) or ``"long"`` (random pairs with a long shortest path).
    :param reward_type: ``"dense"`` (negative distance) or ``"sparse"`` (0 on success,
        -1 otherwise).
    :param render_mode: ``None`` or ``"rgb_array"`` (a 480x480 view with the goal drawn).
    :param min_path_length: ``task="long"``: the shortest path between start and goal is
        at least this long (the test task's is about 10 to 15).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    image_size = 48  # of the scene's observation renderer (images in the image env)

    def __init__(
        self,
        task: str = "train",
        reward_type: str = "dense",
        render_mode: str | None = None,
        min_path_length: float = LONG_PATH_LENGTH,
    ) -> None:
        check_env_arguments(task, reward_type, render_mode, POINTMASS_TASKS)
        if not 0 <= min_path_length <= 12:
            raise ValueError(
                f"min_path_length must lie in [0, 12] (longer paths are too rare), "
                f"got {min_path_length}"
            )
        self.task = task
        self.min_path_length = float(min_path_length)
        self.reward_type = reward_type
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.goal_space = spaces.Box(
            geometry.ARENA_LOW, geometry.ARENA_HIGH, shape=(2,), dtype=np.float32
        )
        self.observation_space = self._make_observation_space()
        self._position = np.zeros(2, dtype=np.float32)
        self._goal = np.zeros(2, dtype=np.float32)
        self._goal_observation: np.ndarray | None = None
        self._scene: PointmassScene | None = None

    def _make_observation_space(self) -> spaces.Dict:
        return spaces.Dict({key: self.goal_space for key in GOAL_KEYS})

    # ----------------------------------------------------------------- distributions
    def sample_starts(self, n: int) -> np.ndarray:
        """Start positions of this env's task distribution, shape ``(n, 2)``."""
        if self.task == "test":
            return geometry.sample_valid_states(self.np_random, n, TEST_START_LOW, TEST_START_HIGH)
        if self.task == "long":
            return self._long_pairs(n)[0]
        return geometry.sample_valid_states(self.np_random, n)

    def _long_pairs(
        self, n: int, start: np.ndarray | None = None, goal: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        return geometry.sample_long_horizon_pairs(
            self.np_random, n, self.min_path_length, start=start, goal=goal
        )

    def sample_goal_positions(self, n: int) -> np.ndarray:
        """Goal positions of this env's task distribution, shape ``(n, 2)``, float32."""
        if self.task == "test":
            goals = geometry.sample_valid_states(self.np_random, n, TEST_GOAL_LOW, TEST_GOAL_HIGH)
        elif self.task == "long":
            goals = self._long_pairs(n)[1]
        else:
            goals = geometry.sample_valid_states(self.np_random, n)
        return goals.astype(np.float32)

    def sample_goals(self, n: int) -> np.ndarray:
        """Goals of this env's task distribution in the observation's goal format
        (what a relabelling replay buffer draws "environment goals" from)."""
        return self.sample_goal_positions(n)

    # ----------------------------------------------------------------------- gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"state", "goal"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; use 'state' and 'goal'")
        position = self._check_point("state", options["state"]) if "state" in options else None
        goal = self._check_point("goal", options["goal"]) if "goal" in options else None
        if self.task == "long" and (position is None or goal is None):
            starts, goals = self._long_pairs(1, start=position, goal=goal)
            position, goal = starts[0].astype(np.float32), goals[0].astype(np.float32)
        if position is None:
            position = self.sample_starts(1)[0].astype(np.float32)
        if goal is None:
            goal = self.sample_goal_positions(1)[0]
        self._position, self._goal = position, goal
        self._goal_observation = self._goal_representation(goal)
        distance = self._distance()
        return self._observation(), self._info(distance)

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._goal_observation is None:
            raise RuntimeError("call reset() before step()")
        x, y = self._position.tolist()
        self._position = np.array(geometry.step(x, y, *check_action(action)), dtype=np.float32)
        distance = self._distance()
        if self.reward_type == "dense":
            reward = -distance
        else:
            reward = 0.0 if distance < SUCCESS_DISTANCE else -1.0
        return self._observation(), reward, False, False, self._info(distance)

    def compute_reward(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None
    ) -> np.ndarray:
        """Rewards for any batch of goals (as SB3's HER calls it); ``info`` is unused."""
        return self.state_reward(
            self.goal_positions(achieved_goal), self.goal_positions(desired_goal)
        )

    def state_reward(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """The reward of a batch of true goal positions ``(..., 2)`` (paper Eq. 2: minus
        the distance, or the sparse 0 / -1)."""
        distance = goal_distance(achieved, desired)
        if self.reward_type == "dense":
            return -distance
        return -(distance >= SUCCESS_DISTANCE).astype(np.float64)

    def goal_positions(self, goals: np.ndarray) -> np.ndarray:
        """True positions of a batch of goals in this env's goal representation."""
        goals = np.asarray(goals)
        if goals.shape[-1:] != (2,):
            raise ValueError(f"goals must have shape (..., 2), got {goals.shape}")
        return goals

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.scene.view(self._position, self._goal)

    def close(self) -> None:
        if self._scene is not None:
            self._scene.close()
            self._scene = None

    # ---------------------------------------------------------------------- helpers
    @property
    def scene(self) -> PointmassScene:
        """The MuJoCo scene, created on first use (state envs that never render skip it)."""
        if self._scene is None:
            self._scene = PointmassScene(self.image_size)
        return self._scene

    def _goal_representation(self, goal: np.ndarray) -> np.ndarray:
        return goal

    def _observation(self) -> dict[str, np.ndarray]:
        position = self._position.copy()
        return {
            "observation": position,
            "achieved_goal": position.copy(),
            "desired_goal": self._goal_observation.copy(),
        }

    def _distance(self) -> float:
        return point_distance(*self._position.tolist(), *self._goal.tolist())

    def _info(self, distance: float) -> dict[str, Any]:
        return {
            "distance": distance,
            "is_success": distance < SUCCESS_DISTANCE,
            "is_success_1.5": distance < LOOSE_SUCCESS_DISTANCE,
        }

    @staticmethod
    def _check_point(name: str, point: Any) -> np.ndarray:
        values = np.asarray(point, dtype=np.float64)
        if values.shape != (2,):
            raise ValueError(
                f"options[{name!r}] must have shape (2,), got {values.shape}: {point!r}"
            )
        if not geometry.is_valid_state(values):
            raise ValueError(
                f"options[{name!r}] = {values.tolist()} is inside a wall or outside the arena "
                f"(valid centres lie in [{geometry.ARENA_LOW}, {geometry.ARENA_HIGH}]^2 "
                "outside the inflated walls)"
            )
        return values.astype(np.float32)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_scene"] = None  # OpenGL contexts do not pickle; rebuilt on first use
        return state


class PointmassUWallImageEnv(PointmassUWallEnv):
    """The pointmass with image observations and image goals (48x48x3 uint8).

    The goal is an image of the disc at the goal position. The reward is the
    true-position reward (paper Eq. 2): the true state is stamped exactly into every
    image (``gym_ptp.envs.state_stamp``), so ``compute_reward`` on relabelled image
    goals, which is all SB3's HER passes, equals the reward on the true positions.
    ``info`` also carries ``state_observation``, ``state_achieved_goal`` and
    ``state_desired_goal``.

    :param image_size: side of the square observation images in pixels.
    """

    def __init__(
        self,
        task: str = "train",
        reward_type: str = "dense",
        render_mode: str | None = None,
        image_size: int = 48,
        min_path_length: float = LONG_PATH_LENGTH,
    ) -> None:
        self.image_size = image_size
        super().__init__(
            task=task,
            reward_type=reward_type,
            render_mode=render_mode,
            min_path_length=min_path_length,
        )

    def _make_observation_space(self) -> spaces.Dict:
        return image_goal_space(self.image_size)

    def _goal_representation(self, goal: np.ndarray) -> np.ndarray:
        return self.scene.observation(goal)

    def _observation(self) -> dict[str, np.ndarray]:
        return image_goal_observation(
            self.scene.observation(self._position), self._goal_observation
        )

    def _info(self, distance: float) -> dict[str, Any]:
        return with_true_states(super()._info(distance), self._position, self._goal)

    def goal_positions(self, goals: np.ndarray) -> np.ndarray:
        """True positions read back exactly from a batch of goal images."""
        return read_state(goals, 2, (self.image_size, self.image_size, 3))

    def sample_goals(self, n: int) -> np.ndarray:
        """Goal images of this env's task distribution, shape ``(n, H, W, 3)``."""
        return np.stack([self.scene.observation(goal) for goal in self.sample_goal_positions(n)])
