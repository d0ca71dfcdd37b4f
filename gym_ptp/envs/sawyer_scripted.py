"""A scripted expert for Sawyer push and reach: a baseline to compare learners with.

It goes behind the puck (around it when the straight way is blocked), pushes it to
its goal along the line through the puck, correcting sideways drift, and then moves
the hand to the hand goal. It solves the test task within the 100-step episode.
"""

from __future__ import annotations

import numpy as np

from gym_ptp.envs.sawyer_push import ACTION_SCALE, AREA_HIGH, AREA_LOW

PUCK_AT_GOAL = 0.015
# Hand positions relative to the puck, along the push direction and across it.
BEHIND = 0.065
LINED_UP_ALONG = -0.045
LINED_UP_ACROSS = 0.015
PATH_CLEARANCE = 0.05
AROUND_ACROSS = 0.09
AROUND_ALONG = -0.03


def _segment_distance(start: np.ndarray, end: np.ndarray, point: np.ndarray) -> float:
    span = end - start
    t = np.clip((point - start) @ span / max(float(span @ span), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(start + t * span - point))


def _toward(hand: np.ndarray, target: np.ndarray) -> np.ndarray:
    return np.clip((target - hand) / ACTION_SCALE, -1.0, 1.0)


def scripted_action(state: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The expert's action for a true ``state`` and ``goal`` (hand x, y, puck x, y)."""
    state, goal = np.asarray(state, np.float64), np.asarray(goal, np.float64)
    hand, puck = state[:2], state[2:]
    to_goal = goal[2:] - puck
    distance = float(np.linalg.norm(to_goal))
    if distance < PUCK_AT_GOAL:
        return _toward(hand, goal[:2])
    along_unit = to_goal / distance
    across_unit = np.array([-along_unit[1], along_unit[0]])
    along, across = (hand - puck) @ along_unit, (hand - puck) @ across_unit
    if along < LINED_UP_ALONG and abs(across) < LINED_UP_ACROSS:
        speed = min(1.0, (distance + 0.005) / ACTION_SCALE)
        push = along_unit * speed - across_unit * across / ACTION_SCALE
        return np.clip(push, -1.0, 1.0)
    target = np.clip(puck - along_unit * BEHIND, AREA_LOW, AREA_HIGH)
    if _segment_distance(hand, target, puck) < PATH_CLEARANCE:
        side = 1.0 if across >= 0 else -1.0
        for sign in (side, -side):
            waypoint = puck + across_unit * sign * AROUND_ACROSS + along_unit * AROUND_ALONG
            if np.all(waypoint >= AREA_LOW - 0.02) and np.all(waypoint <= AREA_HIGH + 0.02):
                break
        target = np.clip(waypoint, AREA_LOW, AREA_HIGH)
    return _toward(hand, target)
