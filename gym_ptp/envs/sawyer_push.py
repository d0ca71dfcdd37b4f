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

AREA_LOW = np.array([-0.2, 0.5])
AREA_HIGH = np.array([0.2, 0.7])
# The hand may leave the area by this much (it overshoots its clipped mocap target by
# up to 1.5 mm in fast reversals), and hand and puck heights may be off by this much,
# before the step counts as physically unstable. The declared observation and goal
# spaces are the area widened by it, so every state the env reports (and relabels as
# a goal) lies inside them.
STATE_MARGIN = 0.01
# The walls hold the puck centre inside the area up to their contacts' give (0.15 mm
# measured); beyond this the step counts as unstable.
PUCK_WALL_TOLERANCE = 0.001
# Puck and gripper footprints may overlap by this much (contacts are soft; 0.2 mm is
# the most measured) before the step counts as unstable; reset options accept it too.
PENETRATION_TOLERANCE = 0.003
HAND_HEIGHT = 0.06
# The hand points straight down (its x axis along -z): a quarter turn about world y.
HAND_QUAT = np.array([1.0, 0.0, 1.0, 0.0]) / math.sqrt(2.0)
PUCK_RADIUS = 0.04
PUCK_HALF_HEIGHT = 0.02
# The closed gripper's footprint in the table plane (measured from the model; nothing
# else of the arm comes below 0.099 m, above the puck's top): two fingers (pad and
# claw), each 3 cm long in x and reaching from 1.4 cm to 2.3 cm either side of the
# hand in y. The 2.8 cm gap between them is narrower than the puck, whose rim can
# sink 2.5 mm into it.
FINGER_HALF_LENGTH = 0.015
FINGER_INNER, FINGER_OUTER = 0.014, 0.023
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
# Rejection sampling gives up after this many rounds (each redraws every rejected
# sample); a possible request needs a handful.
MAX_SAMPLING_ROUNDS = 1000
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


def overlapping(hand: np.ndarray, puck: np.ndarray, clearance: float = 0.0) -> np.ndarray:
    """Whether the puck (centre ``puck``) comes within ``clearance`` of either finger of
    the gripper at ``hand``; any batch shape ``(..., 2)``. A negative ``clearance``
    allows that much overlap."""
    offset = np.asarray(puck, np.float64) - np.asarray(hand, np.float64)
    along = np.maximum(np.abs(offset[..., 0]) - FINGER_HALF_LENGTH, 0.0)
    # Distance across, from the puck centre to the nearer finger's strip in y.
    across = np.abs(offset[..., 1])
    across = np.maximum(np.maximum(FINGER_INNER - across, across - FINGER_OUTER), 0.0)
    return np.hypot(along, across) < PUCK_RADIUS + clearance


def _check_count(n: Any) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n!r}")
    return int(n)


def _rejection_sample(samples: np.ndarray, fill: Any, invalid: Any, what: str) -> np.ndarray:
    """Fill ``samples`` by rejection: ``fill(samples, rows)`` draws the given rows in
    place, ``invalid(states)`` returns the indices of rejected ones, which are drawn
    again. Raises ``RuntimeError`` if some are still rejected after
    ``MAX_SAMPLING_ROUNDS`` rounds, so an impossible request fails instead of hanging."""
    todo = np.arange(len(samples))
    for _ in range(MAX_SAMPLING_ROUNDS):
        if todo.size == 0:
            return samples
        fill(samples, todo)
        todo = todo[invalid(samples[todo])]
    if todo.size == 0:
        return samples
    n = len(samples)
    raise RuntimeError(
        f"could not sample {what}: {todo.size} of {n} samples were still rejected after "
        f"{MAX_SAMPLING_ROUNDS} rounds (are the area, start and clearance settings "
        "compatible?)"
    )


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
        check_env_arguments(task, reward_type, render_mode)
        self.task = task
        self.reward_type = reward_type
        self.render_mode = render_mode
        self.frame_skip = FRAME_SKIP
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        # States and goals: the area widened by STATE_MARGIN, where the physics may take
        # hand and puck without being flagged unstable.
        self.goal_space = spaces.Box(
            np.tile(AREA_LOW - STATE_MARGIN, 2).astype(np.float32),
            np.tile(AREA_HIGH + STATE_MARGIN, 2).astype(np.float32),
        )
        self.observation_space = self._make_observation_space()
        self._goal = np.zeros(4, dtype=np.float32)
        self._goal_observation: np.ndarray | None = None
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
        return spaces.Dict({key: self.goal_space for key in GOAL_KEYS})

    # ----------------------------------------------------------------- distributions
    def sample_starts(self, n: int) -> np.ndarray:
        """Start states (hand, puck) of this env's task distribution, shape ``(n, 4)``."""
        n = _check_count(n)
        rng = self.np_random
        if self.task == "test":
            hand = rng.uniform(TEST_HAND_LOW, TEST_HAND_HIGH, size=(n, 2))
            puck = rng.uniform(TEST_PUCK_LOW, TEST_PUCK_HIGH, size=(n, 2))
            return np.concatenate([hand, puck], axis=1).astype(np.float32)
        states = np.empty((n, 4))
        states[:, :2] = rng.uniform(AREA_LOW, AREA_HIGH, size=(n, 2))

        def fill(states: np.ndarray, rows: np.ndarray) -> None:
            # Only the puck is redrawn, so the hand stays uniform over the area.
            angle = rng.uniform(0.0, 2.0 * math.pi, size=rows.size)
            radius = TRAIN_PUCK_DISTANCE * np.sqrt(rng.uniform(size=rows.size))
            states[rows, 2:] = states[rows, :2] + radius[:, None] * np.stack(
                [np.cos(angle), np.sin(angle)], axis=1
            )

        return _rejection_sample(states, fill, self._invalid_pairs, "start states").astype(
            np.float32
        )

    def sample_goal_positions(self, n: int) -> np.ndarray:
        """Goal states of this env's task distribution, shape ``(n, 4)``, float32; for the
        test task each goal swaps the hand and puck of a freshly drawn start."""
        if self.task == "test":
            return self.sample_starts(n)[:, [2, 3, 0, 1]]
        return self.sample_valid_states(n)

    def sample_goals(self, n: int) -> np.ndarray:
        """Goals of this env's task distribution in the observation's goal format
        (what a relabelling replay buffer draws "environment goals" from)."""
        return self.sample_goal_positions(n)

    def sample_valid_states(self, n: int) -> np.ndarray:
        """States with hand and puck anywhere in the area, not touching, ``(n, 4)``."""
        low, high = np.tile(AREA_LOW, 2), np.tile(AREA_HIGH, 2)

        def fill(states: np.ndarray, rows: np.ndarray) -> None:
            states[rows] = self.np_random.uniform(low, high, size=(rows.size, 4))

        states = np.empty((_check_count(n), 4))
        return _rejection_sample(states, fill, self._invalid_pairs, "valid states").astype(
            np.float32
        )

    @staticmethod
    def _invalid_pairs(states: np.ndarray) -> np.ndarray:
        """Indices of sampled states whose puck leaves the area or comes within
        ``START_CLEARANCE`` of the gripper."""
        puck = states[:, 2:]
        outside = np.any((puck < AREA_LOW) | (puck > AREA_HIGH), axis=-1)
        return np.flatnonzero(outside | overlapping(states[:, :2], puck, START_CLEARANCE))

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
        # A clean slate (warm starts, warnings, time), whatever the last episode did.
        mujoco.mj_resetData(self.model, self.data)
        self._place(self.data, start)
        self.data.mocap_pos[self._hand_marker, :2] = goal[:2]
        self.data.mocap_pos[self._puck_marker, :2] = goal[2:]
        mujoco.mj_forward(self.model, self.data)
        self._warnings = self._warning_count()
        self._goal_observation = self._goal_representation(goal)
        state = self._state()
        return self._observation(state), self._info(state, unstable=False)

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        if self._goal_observation is None:
            raise RuntimeError("call reset() before step()")
        ax, ay = check_action(action)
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
        unstable = self._unstable()
        state = self._state()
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
        return self.state_reward(
            self.goal_positions(achieved_goal), self.goal_positions(desired_goal)
        )

    def state_reward(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """The reward of a batch of true goal states ``(..., 4)`` (hand xy, puck xy):
        minus the hand and puck distances (paper Eq. 2), or the sparse 0 / -1."""
        # Exactly the operations of the step reward (point_distance, then hand + puck),
        # so relabelled rewards equal the returned ones bit for bit.
        hand = goal_distance(achieved[..., 0:2], desired[..., 0:2])
        puck = goal_distance(achieved[..., 2:4], desired[..., 2:4])
        if self.reward_type == "dense":
            return -(hand + puck)
        threshold = SUCCESS_THRESHOLDS[0]
        return -((hand >= threshold) | (puck >= threshold)).astype(np.float64)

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
        """Set ``data`` to rest with the hand (and its mocap) and the puck at ``state``.

        A puck centre outside the area (by at most ``PUCK_WALL_TOLERANCE``, as the walls'
        give allows) is placed on the area's edge: placed inside a wall, the stiff
        contact would shoot it out."""
        hand = np.array([state[0], state[1], HAND_HEIGHT])
        puck = np.clip(np.asarray(state[2:4], np.float64), AREA_LOW, AREA_HIGH)
        data.qvel[:] = 0.0
        data.qpos[self._arm_qpos] = self._solve_arm(data, hand)
        data.qpos[self._puck_qpos : self._puck_qpos + 7] = (
            puck[0],
            puck[1],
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
        """Hand and puck positions, float32. Only after a step flagged unstable can they
        leave the observation space (or be NaN); they are then moved into it."""
        xpos = self.data.xpos
        state = np.array(
            (xpos[self._hand, 0], xpos[self._hand, 1], xpos[self._puck, 0], xpos[self._puck, 1]),
            dtype=np.float32,
        )
        if not np.all(np.isfinite(state)):
            state = np.where(np.isfinite(state), state, np.tile((AREA_LOW + AREA_HIGH) / 2, 2))
        return np.clip(state, self.goal_space.low, self.goal_space.high)

    def _warning_count(self) -> int:
        return sum(int(self.data.warning[w].number) for w in _UNSTABLE_WARNINGS)

    def _unstable(self) -> bool:
        """Whether the simulator reported instability, the state is not finite, hand or
        puck left the area or their height by more than ``STATE_MARGIN``, or the puck
        got into the gripper by more than ``PENETRATION_TOLERANCE``."""
        warnings = self._warning_count()
        if warnings != self._warnings:
            self._warnings = warnings
            return True
        data = self.data
        if not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))):
            return True
        hand, puck = data.xpos[self._hand], data.xpos[self._puck]
        for body, margin, height in (
            (hand, STATE_MARGIN, HAND_HEIGHT),
            (puck, PUCK_WALL_TOLERANCE, PUCK_HALF_HEIGHT),
        ):
            inside = (
                AREA_LOW[0] - margin <= body[0] <= AREA_HIGH[0] + margin
                and AREA_LOW[1] - margin <= body[1] <= AREA_HIGH[1] + margin
                and abs(body[2] - height) <= STATE_MARGIN
            )
            if not inside:
                return True
        return bool(overlapping(hand[:2], puck[:2], -PENETRATION_TOLERANCE))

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
        hand = point_distance(hx, hy, gx, gy)
        puck = point_distance(px, py, gpx, gpy)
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
        # Every state a stable step can report is accepted (hand up to STATE_MARGIN
        # outside the area, puck up to PUCK_WALL_TOLERANCE, overlap up to
        # PENETRATION_TOLERANCE), so reached states can be reset to.
        margin = np.array([STATE_MARGIN] * 2 + [PUCK_WALL_TOLERANCE] * 2)
        low, high = np.tile(AREA_LOW, 2) - margin, np.tile(AREA_HIGH, 2) + margin
        if np.any(state < low) or np.any(state > high):
            raise ValueError(
                f"options[{name!r}] = {state.tolist()} leaves the area x in "
                f"[{AREA_LOW[0]}, {AREA_HIGH[0]}], y in [{AREA_LOW[1]}, {AREA_HIGH[1]}] "
                f"(by more than {STATE_MARGIN} m for the hand, {PUCK_WALL_TOLERANCE} m "
                "for the puck)"
            )
        if overlapping(state[:2], state[2:], -PENETRATION_TOLERANCE):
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
        self.image_size = image_size
        super().__init__(task=task, reward_type=reward_type, render_mode=render_mode)

    def _make_observation_space(self) -> spaces.Dict:
        return image_goal_space(self.image_size)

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
        return image_goal_observation(self._image(self.data, state), self._goal_observation)

    def _info(self, state: np.ndarray, unstable: bool) -> dict[str, Any]:
        return with_true_states(super()._info(state, unstable), state, self._goal)

    def goal_positions(self, goals: np.ndarray) -> np.ndarray:
        """True states read back exactly from a batch of goal images, channel-last
        ``(..., H, W, 3)`` or channel-first ``(..., 3, H, W)`` (SB3's VecTransposeImage)."""
        return read_state(goals, 4, (self.image_size, self.image_size, 3))

    def sample_goals(self, n: int) -> np.ndarray:
        """Goal images of this env's task distribution, shape ``(n, H, W, 3)``."""
        return np.stack([self.render_state(goal) for goal in self.sample_goal_positions(n)])
