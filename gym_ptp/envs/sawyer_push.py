"""Sawyer push and reach (paper A.2): state and image goal environments in MuJoCo.

A Rethink Sawyer arm (the model metaworld ships, loaded from the installed package at
run time) pushes a puck on a table. A mocap body welded to the hand moves it in the
horizontal plane at a fixed height, 0.02 m per unit action per step; the gripper is
held closed. The goal is where the puck and the hand should be: hand x, hand y, puck x,
puck y, all inside the 40 cm x 20 cm area x in [-0.2, 0.2], y in [0.5, 0.7].
``task="train"`` starts the puck close to the hand and draws goals over the whole area;
``task="test"`` starts hand and puck in opposite corners with their goals swapped.
"""

from __future__ import annotations

import importlib.util
import math
import string
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from gym_ptp.envs.state_stamp import read_state, stamp_state

TASKS = ("train", "test")
REWARD_TYPES = ("dense", "sparse")
AREA_LOW = np.array([-0.2, 0.5])
AREA_HIGH = np.array([0.2, 0.7])
# Observations may leave the area by this much (the hand lags its mocap target, the
# puck presses a few millimetres into a wall) before the physics counts as unstable.
OBSERVATION_MARGIN = 0.05
UNSTABLE_MARGIN = 0.01
HAND_HEIGHT = 0.06
# The hand points straight down (its x axis along -z): a quarter turn about world y.
HAND_QUAT = np.array([1.0, 0.0, 1.0, 0.0]) / math.sqrt(2.0)
PUCK_RADIUS = 0.04
PUCK_HALF_HEIGHT = 0.02
# Half extents of the closed gripper's footprint in the table plane (measured from
# the model: two 3 cm wide pads whose outer faces lie 2.3 cm either side of the hand).
HAND_HALF_EXTENTS = np.array([0.015, 0.023])
# How far each finger is moved in from metaworld's open position and fixed there.
FINGER_CLOSING = 0.03
START_CLEARANCE = 0.005
ACTION_SCALE = 0.02
MAX_LEAD = 0.03
FRAME_SKIP = 50
SUCCESS_THRESHOLDS = (0.06, 0.08, 0.12)
TRAIN_PUCK_DISTANCE = 0.075
# Test start boxes (SPEC.md): hand near one corner, puck near the opposite one.
TEST_HAND_LOW, TEST_HAND_HIGH = np.array([0.15, 0.65]), np.array([0.20, 0.70])
TEST_PUCK_LOW, TEST_PUCK_HIGH = np.array([-0.15, 0.55]), np.array([-0.10, 0.60])
ARM_JOINTS = tuple(f"right_j{i}" for i in range(7))
# The Sawyer's neutral posture turned to face the table; inverse kinematics starts from
# it every time, so a hand position always gives the same arm posture.
ARM_NOMINAL = np.array([math.pi / 2, -1.18, 0.0, 2.18, 0.0, 0.57, 3.3])
IK_ITERATIONS = 50
IK_TOLERANCE = 1e-6
IK_DAMPING = 1e-4
_UNSTABLE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
)
VIEW_SIZE = 480


def metaworld_assets() -> Path:
    """The ``assets`` folder of the installed metaworld package, found without importing
    it (metaworld pins an older MuJoCo; only its model files are used)."""
    spec = importlib.util.find_spec("metaworld")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError(
            "the Sawyer environments load the robot model from the metaworld package; "
            "install it without its dependencies: pip install --no-deps metaworld==3.1.1"
        )
    assets = Path(spec.submodule_search_locations[0]) / "assets"
    if not (assets / "objects" / "assets" / "xyz_base.xml").is_file():
        raise FileNotFoundError(f"no Sawyer model (objects/assets/xyz_base.xml) under {assets}")
    return assets


def build_model() -> mujoco.MjModel:
    """Compile the scene: this project's table, puck, walls and camera around the Sawyer.

    Two changes are made to the arm through ``mujoco.MjSpec`` instead of in a copy of
    its files: the finger joints are removed with the fingers fixed closed (so the puck
    can never slip between them), and gravity is compensated on every arm body (so the
    mocap weld holds the hand at its height without sagging).
    """
    template = resources.files("gym_ptp").joinpath("assets/sawyer_push.xml").read_text()
    xml = string.Template(template).substitute(metaworld_assets=metaworld_assets())
    spec = mujoco.MjSpec.from_string(xml)
    for joint, side in (("r_close", 1.0), ("l_close", -1.0)):
        finger = spec.joint(joint).parent
        finger.pos[1] += side * FINGER_CLOSING
        spec.delete(spec.joint(joint))
    for body in spec.body("base").find_all(mujoco.mjtObj.mjOBJ_BODY):
        body.gravcomp = 1.0
    for site in spec.sites:
        site.group = 5  # metaworld's debugging markers; groups 3-5 are not drawn
    for pad in ("rightpad_geom", "leftpad_geom"):
        spec.geom(pad).rgba = [0.1, 0.85, 0.1, 1.0]
    spec.body("mocap").quat = HAND_QUAT
    return spec.compile()


def goal_distances(achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
    """Hand and puck distances, shape ``(..., 2)``, for goals of shape ``(..., 4)``."""
    diff = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, np.float64)
    squared = diff * diff
    return np.sqrt(squared[..., 0::2] + squared[..., 1::2])


def overlapping(hand: np.ndarray, puck: np.ndarray, clearance: float = 0.0) -> np.ndarray:
    """Whether the puck (centre ``puck``) comes within ``clearance`` of the gripper's
    footprint at ``hand``; any batch shape ``(..., 2)``."""
    offset = np.abs(np.asarray(puck, np.float64) - np.asarray(hand, np.float64))
    outside = np.maximum(offset - HAND_HALF_EXTENTS, 0.0)
    return np.hypot(outside[..., 0], outside[..., 1]) < PUCK_RADIUS + clearance


class SawyerPushAndReachEnv(gym.Env):
    """Push the puck to its goal and move the hand to its own goal; state observations.

    Observation and goals are (hand x, hand y, puck x, puck y), float32, in metres.

    :param task: ``"train"`` (puck starts within 0.075 m of the hand, goals anywhere in
        the area) or ``"test"`` (opposite corners, goals swapped).
    :param reward_type: ``"dense"`` (minus the sum of hand and puck distances) or
        ``"sparse"`` (0 when both are under 0.06 m, else -1).
    :param render_mode: ``None`` or ``"rgb_array"`` (a 480x480 view with goals drawn).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}

    def __init__(
        self, task: str = "train", reward_type: str = "dense", render_mode: str | None = None
    ) -> None:
        if task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {task!r}")
        if reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type must be one of {REWARD_TYPES}, got {reward_type!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.task = task
        self.reward_type = reward_type
        self.render_mode = render_mode
        self.frame_skip = FRAME_SKIP
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.goal_space = spaces.Box(
            np.tile(AREA_LOW, 2).astype(np.float32), np.tile(AREA_HIGH, 2).astype(np.float32)
        )
        self.state_space = spaces.Box(
            np.tile(AREA_LOW - OBSERVATION_MARGIN, 2).astype(np.float32),
            np.tile(AREA_HIGH + OBSERVATION_MARGIN, 2).astype(np.float32),
        )
        self.observation_space = self._make_observation_space()
        self._goal = np.zeros(4, dtype=np.float32)
        self._build()

    def _build(self) -> None:
        """Create the model, the simulation data and everything that refers to them."""
        self.model = build_model()
        self.data = mujoco.MjData(self.model)
        self._goal_data = mujoco.MjData(self.model)
        self._hand = self.model.body("hand").id
        self._puck = self.model.body("puck").id
        self._mocap = int(self.model.body("mocap").mocapid[0])
        self._hand_marker = int(self.model.body("hand_goal").mocapid[0])
        self._puck_marker = int(self.model.body("puck_goal").mocapid[0])
        self._puck_qpos = int(self.model.joint("puck").qposadr[0])
        self._puck_qvel = int(self.model.joint("puck").dofadr[0])
        joints = [self.model.joint(name) for name in ARM_JOINTS]
        self._arm_qpos = np.array([int(j.qposadr[0]) for j in joints])
        self._arm_dofs = np.array([int(j.dofadr[0]) for j in joints])
        self._arm_low = np.array([j.range[0] for j in joints])
        self._arm_high = np.array([j.range[1] for j in joints])
        self._observation_renderer: Any = None
        self._view_renderer: Any = None

    def _make_observation_space(self) -> spaces.Dict:
        return spaces.Dict(
            {
                "observation": self.state_space,
                "achieved_goal": self.state_space,
                "desired_goal": self.goal_space,
            }
        )

    # ----------------------------------------------------------------- distributions
    def sample_starts(self, n: int) -> np.ndarray:
        """Start states (hand, puck) of this env's task distribution, shape ``(n, 4)``."""
        rng = self.np_random
        if self.task == "test":
            hand = rng.uniform(TEST_HAND_LOW, TEST_HAND_HIGH, size=(n, 2))
            puck = rng.uniform(TEST_PUCK_LOW, TEST_PUCK_HIGH, size=(n, 2))
            return np.concatenate([hand, puck], axis=1).astype(np.float32)
        hand = rng.uniform(AREA_LOW, AREA_HIGH, size=(n, 2))
        puck = np.empty_like(hand)
        todo = np.arange(n)
        while todo.size:
            angle = rng.uniform(0.0, 2.0 * math.pi, size=todo.size)
            radius = TRAIN_PUCK_DISTANCE * np.sqrt(rng.uniform(size=todo.size))
            puck[todo] = hand[todo] + radius[:, None] * np.stack(
                [np.cos(angle), np.sin(angle)], axis=1
            )
            todo = todo[self._invalid_pairs(hand[todo], puck[todo], START_CLEARANCE)]
        return np.concatenate([hand, puck], axis=1).astype(np.float32)

    def sample_goal_positions(self, n: int) -> np.ndarray:
        """Goal states of this env's task distribution, shape ``(n, 4)``, float32; for the
        test task each goal swaps the hand and puck of a freshly drawn start."""
        if self.task == "test":
            return self.sample_starts(n)[:, [2, 3, 0, 1]]
        return self._sample_separated(n)

    def sample_goals(self, n: int) -> np.ndarray:
        """Goals of this env's task distribution in the observation's goal format
        (what a relabelling replay buffer draws "environment goals" from)."""
        return self.sample_goal_positions(n)

    def sample_valid_states(self, n: int) -> np.ndarray:
        """States with hand and puck anywhere in the area, not touching, ``(n, 4)``."""
        return self._sample_separated(n)

    def _sample_separated(self, n: int) -> np.ndarray:
        states = np.empty((n, 4))
        todo = np.arange(n)
        while todo.size:
            states[todo] = self.np_random.uniform(
                np.tile(AREA_LOW, 2), np.tile(AREA_HIGH, 2), size=(todo.size, 4)
            )
            todo = todo[self._invalid_pairs(states[todo, :2], states[todo, 2:], START_CLEARANCE)]
        return states.astype(np.float32)

    @staticmethod
    def _invalid_pairs(hand: np.ndarray, puck: np.ndarray, clearance: float) -> np.ndarray:
        outside = np.any((puck < AREA_LOW) | (puck > AREA_HIGH), axis=-1)
        return np.flatnonzero(outside | overlapping(hand, puck, clearance))

    # ----------------------------------------------------------------------- gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"state", "goal"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; use 'state' and 'goal'")
        start = (
            self._check_state("state", options["state"])
            if "state" in options
            else self.sample_starts(1)[0]
        )
        if "goal" in options:
            goal = self._check_state("goal", options["goal"])
        elif self.task == "test":
            goal = start[[2, 3, 0, 1]]
        else:
            goal = self.sample_goal_positions(1)[0]
        self._goal = goal
        self._place(self.data, start)
        self.data.mocap_pos[self._hand_marker, :2] = goal[:2]
        self.data.mocap_pos[self._puck_marker, :2] = goal[2:]
        mujoco.mj_forward(self.model, self.data)
        self._warnings = self._warning_count()
        self._goal_observation = self._goal_representation(goal)
        state = self._state()
        return self._observation(state), self._info(state, unstable=False)

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        ax, ay = self._check_action(action)
        hand, target = self.data.xpos[self._hand], self.data.mocap_pos[self._mocap]
        x, y = target[0] + ax * ACTION_SCALE, target[1] + ay * ACTION_SCALE
        # A hand held back by the puck may trail its target by at most MAX_LEAD, so the
        # target never winds up a large hidden offset that the observation cannot show.
        lead_x, lead_y = x - hand[0], y - hand[1]
        lead = math.sqrt(lead_x * lead_x + lead_y * lead_y)
        if lead > MAX_LEAD:
            x, y = hand[0] + lead_x * MAX_LEAD / lead, hand[1] + lead_y * MAX_LEAD / lead
        target[0] = min(max(x, AREA_LOW[0]), AREA_HIGH[0])
        target[1] = min(max(y, AREA_LOW[1]), AREA_HIGH[1])
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        mujoco.mj_kinematics(self.model, self.data)
        state = self._state()
        unstable = self._unstable(state)
        info = self._info(state, unstable)
        if self.reward_type == "dense":
            reward = -info["hand_and_puck_distance"]
        else:
            reward = 0.0 if info["is_success"] else -1.0
        return self._observation(state), reward, False, unstable, info

    def compute_reward(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None
    ) -> np.ndarray:
        """Rewards for any batch of goals (as SB3's HER calls it); ``info`` is unused."""
        distances = goal_distances(
            self.goal_positions(achieved_goal), self.goal_positions(desired_goal)
        )
        if self.reward_type == "dense":
            return -distances.sum(axis=-1)
        return -np.any(distances >= SUCCESS_THRESHOLDS[0], axis=-1).astype(np.float64)

    def goal_positions(self, goals: np.ndarray) -> np.ndarray:
        """True states of a batch of goals in this env's goal representation."""
        goals = np.asarray(goals)
        if goals.shape[-1:] != (4,):
            raise ValueError(f"goals must have shape (..., 4), got {goals.shape}")
        return goals

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._view_renderer is None:
            from gym_ptp.envs.rendering import OffscreenRenderer

            self._view_renderer = OffscreenRenderer(
                self.model, VIEW_SIZE, VIEW_SIZE, camera="observation"
            )
        return self._view_renderer.render(self.data)

    def close(self) -> None:
        for renderer in (self._observation_renderer, self._view_renderer):
            if renderer is not None:
                renderer.close()
        self._observation_renderer = self._view_renderer = None

    # ---------------------------------------------------------------------- helpers
    def _place(self, data: mujoco.MjData, state: np.ndarray) -> None:
        """Set ``data`` to rest with the hand (and its mocap) and the puck at ``state``."""
        hand = np.array([state[0], state[1], HAND_HEIGHT])
        data.qvel[:] = 0.0
        data.qpos[self._arm_qpos] = self._solve_arm(data, hand)
        data.qpos[self._puck_qpos : self._puck_qpos + 7] = (
            state[2],
            state[3],
            PUCK_HALF_HEIGHT,
            1.0,
            0.0,
            0.0,
            0.0,
        )
        data.mocap_pos[self._mocap] = hand
        data.mocap_quat[self._mocap] = HAND_QUAT

    def _solve_arm(self, data: mujoco.MjData, hand: np.ndarray) -> np.ndarray:
        """Arm joint angles that put the hand at ``hand`` pointing down (damped least
        squares from ``ARM_NOMINAL``); leaves ``data.qpos`` of the arm at the answer."""
        model, body = self.model, self._hand
        jacobian = np.zeros((6, self.model.nv))
        error = np.zeros(6)
        data.qpos[self._arm_qpos] = ARM_NOMINAL
        for _ in range(IK_ITERATIONS):
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            error[:3] = hand - data.xpos[body]
            mujoco.mju_subQuat(error[3:], HAND_QUAT, data.xquat[body])
            error[3:] = data.xmat[body].reshape(3, 3) @ error[3:]
            if np.max(np.abs(error)) < IK_TOLERANCE:
                break
            mujoco.mj_jacBody(model, data, jacobian[:3], jacobian[3:], body)
            arm = jacobian[:, self._arm_dofs]
            step = arm.T @ np.linalg.solve(arm @ arm.T + IK_DAMPING * np.eye(6), error)
            data.qpos[self._arm_qpos] = np.clip(
                data.qpos[self._arm_qpos] + step, self._arm_low, self._arm_high
            )
        return data.qpos[self._arm_qpos].copy()

    def _state(self) -> np.ndarray:
        xpos = self.data.xpos
        state = np.array(
            (xpos[self._hand, 0], xpos[self._hand, 1], xpos[self._puck, 0], xpos[self._puck, 1]),
            dtype=np.float32,
        )
        return np.clip(state, self.state_space.low, self.state_space.high)

    def _warning_count(self) -> int:
        return sum(int(self.data.warning[w].number) for w in _UNSTABLE_WARNINGS)

    def _unstable(self, state: np.ndarray) -> bool:
        """Whether the simulator reported instability or the puck left the table area."""
        warnings = self._warning_count()
        if warnings != self._warnings:
            self._warnings = warnings
            return True
        puck = self.data.xpos[self._puck]
        return not (
            AREA_LOW[0] - UNSTABLE_MARGIN <= puck[0] <= AREA_HIGH[0] + UNSTABLE_MARGIN
            and AREA_LOW[1] - UNSTABLE_MARGIN <= puck[1] <= AREA_HIGH[1] + UNSTABLE_MARGIN
            and abs(puck[2] - PUCK_HALF_HEIGHT) <= UNSTABLE_MARGIN
        )

    def _goal_representation(self, goal: np.ndarray) -> np.ndarray:
        return goal

    def _observation(self, state: np.ndarray) -> dict[str, Any]:
        return {
            "observation": state,
            "achieved_goal": state.copy(),
            "desired_goal": self._goal.copy(),
        }

    def _info(self, state: np.ndarray, unstable: bool) -> dict[str, Any]:
        hx, hy, px, py = state.tolist()
        gx, gy, gpx, gpy = self._goal.tolist()
        hand = math.hypot(hx - gx, hy - gy)
        puck = math.hypot(px - gpx, py - gpy)
        info: dict[str, Any] = {
            "hand_distance": hand,
            "puck_distance": puck,
            "hand_and_puck_distance": hand + puck,
            "is_success": hand < SUCCESS_THRESHOLDS[0] and puck < SUCCESS_THRESHOLDS[0],
            "physics_unstable": unstable,
        }
        for threshold in SUCCESS_THRESHOLDS:
            info[f"is_success_{threshold}"] = hand < threshold and puck < threshold
        return info

    @staticmethod
    def _check_action(action: Any) -> tuple[float, float]:
        try:
            values = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(
                f"action must be a numeric array of shape (2,), got {action!r}"
            ) from error
        if values.shape != (2,):
            raise ValueError(f"action must have shape (2,), got shape {values.shape}: {action!r}")
        ax, ay = values.tolist()
        if not (math.isfinite(ax) and math.isfinite(ay)):
            raise ValueError(f"action must be finite, got {action!r}")
        return min(max(ax, -1.0), 1.0), min(max(ay, -1.0), 1.0)

    @staticmethod
    def _check_state(name: str, value: Any) -> np.ndarray:
        try:
            state = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"options[{name!r}] must be numeric, got {value!r}") from error
        if state.shape != (4,) or not np.all(np.isfinite(state)):
            raise ValueError(
                f"options[{name!r}] must be 4 finite numbers (hand x, hand y, puck x, "
                f"puck y), got {value!r}"
            )
        low, high = np.tile(AREA_LOW, 2), np.tile(AREA_HIGH, 2)
        if np.any(state < low) or np.any(state > high):
            raise ValueError(
                f"options[{name!r}] = {state.tolist()} leaves the area x in "
                f"[{AREA_LOW[0]}, {AREA_HIGH[0]}], y in [{AREA_LOW[1]}, {AREA_HIGH[1]}]"
            )
        if overlapping(state[:2], state[2:]):
            raise ValueError(f"options[{name!r}] = {state.tolist()} puts the puck into the hand")
        return state.astype(np.float32)

    def __getstate__(self) -> dict[str, Any]:
        """Everything but MuJoCo objects and OpenGL contexts, plus the simulation state."""
        skip = {"model", "data", "_goal_data", "_observation_renderer", "_view_renderer"}
        state = {key: value for key, value in self.__dict__.items() if key not in skip}
        state["_simulation"] = {
            name: np.copy(getattr(self.data, name))
            for name in ("qpos", "qvel", "qacc_warmstart", "mocap_pos", "mocap_quat", "time")
        }
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        simulation = state.pop("_simulation")
        self.__dict__.update(state)
        self._build()
        self.data.time = float(simulation.pop("time"))
        for name, value in simulation.items():
            getattr(self.data, name)[:] = value
        mujoco.mj_forward(self.model, self.data)
        self._warnings = self._warning_count()


class SawyerPushAndReachImageEnv(SawyerPushAndReachEnv):
    """Push and reach with image observations and image goals (48x48x3 uint8).

    Images come from a fixed camera in front of the table, about 55 degrees down; the
    goal is an image of the arm and the puck at the goal state. The reward is the
    true-state reward (paper Eq. 2): the true state is stamped exactly into every image
    (``gym_ptp.envs.state_stamp``), so ``compute_reward`` on relabelled image goals,
    which is all SB3's HER passes, equals the reward on the true states. ``info`` also
    carries ``state_observation``, ``state_achieved_goal`` and ``state_desired_goal``.

    :param image_size: side of the square observation images in pixels (48; 84 as the
        reference code used).
    """

    def __init__(
        self,
        task: str = "train",
        reward_type: str = "dense",
        render_mode: str | None = None,
        image_size: int = 48,
    ) -> None:
        if image_size < 8:
            raise ValueError(f"image_size must be at least 8 pixels, got {image_size}")
        self.image_size = image_size
        super().__init__(task=task, reward_type=reward_type, render_mode=render_mode)

    def _make_observation_space(self) -> spaces.Dict:
        image = spaces.Box(0, 255, shape=(self.image_size, self.image_size, 3), dtype=np.uint8)
        return spaces.Dict({key: image for key in ("observation", "achieved_goal", "desired_goal")})

    def _image(self, data: mujoco.MjData, state: np.ndarray) -> np.ndarray:
        if self._observation_renderer is None:
            from gym_ptp.envs.rendering import OffscreenRenderer

            self._observation_renderer = OffscreenRenderer(
                self.model, self.image_size, self.image_size, "observation", hidden_groups=(2,)
            )
        return stamp_state(self._observation_renderer.render(data), state)

    def render_state(self, state: np.ndarray) -> np.ndarray:
        """The observation image of the arm and the puck at rest at ``state`` (4,)."""
        data = self._goal_data
        self._place(data, np.asarray(state, dtype=np.float64))
        mujoco.mj_forward(self.model, data)
        return self._image(data, np.asarray(state, dtype=np.float32))

    def _goal_representation(self, goal: np.ndarray) -> np.ndarray:
        return self.render_state(goal)

    def _observation(self, state: np.ndarray) -> dict[str, Any]:
        image = self._image(self.data, state)
        return {
            "observation": image,
            "achieved_goal": image.copy(),
            "desired_goal": self._goal_observation.copy(),
        }

    def _info(self, state: np.ndarray, unstable: bool) -> dict[str, Any]:
        info = super()._info(state, unstable)
        info["state_observation"] = state.copy()
        info["state_achieved_goal"] = state.copy()
        info["state_desired_goal"] = self._goal.copy()
        return info

    def goal_positions(self, goals: np.ndarray) -> np.ndarray:
        """True states read back exactly from a batch of goal images."""
        return read_state(goals, 4, (self.image_size, self.image_size, 3))

    def sample_goals(self, n: int) -> np.ndarray:
        """Goal images of this env's task distribution, shape ``(n, H, W, 3)``."""
        return np.stack([self.render_state(goal) for goal in self.sample_goal_positions(n)])
