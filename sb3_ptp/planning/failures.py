"""Failure memory: a segment that overran its budget is not planned again this episode.

A sub-goal the policy could not reach in its budget is one its value is wrong about from
there (it expected the steps, the policy did not take them); the same segment planned
again would fail the same way.
"""

from __future__ import annotations

import numpy as np

#: the repeat radius, as a fraction of the failed segment's length (docs/planning.md
#: measures 0.5 and 1.0 on the tuning set)
FAILED_REGION_FRACTION = 0.5


def repeats_failure(
    failures: list[tuple[np.ndarray, np.ndarray]],
    sources: np.ndarray,
    targets: np.ndarray,
    fraction: float = FAILED_REGION_FRACTION,
) -> np.ndarray:
    """Which segments ``sources -> targets`` repeat one that failed: the source within
    ``fraction`` of the failed segment's length of where it failed, and the target as near
    its sub-goal. ``sources`` and ``targets`` (``(..., goal_dim)``) broadcast against each
    other: ``(m, d)`` and ``(m, d)`` pair them row by row, ``(a, 1, d)`` and ``(1, b, d)``
    give every source with every target, ``(a, b)``.
    """
    repeats = np.zeros(np.broadcast_shapes(sources.shape[:-1], targets.shape[:-1]), dtype=bool)
    for where, subgoal in failures:
        radius = fraction * float(np.linalg.norm(subgoal - where))
        near_where = np.linalg.norm(sources - where, axis=-1) <= radius
        repeats |= near_where & (np.linalg.norm(targets - subgoal, axis=-1) <= radius)
    return repeats


class Failures:
    """The segments of one episode that overran their budgets (falsy while there are none).

    :param region: the repeat radius as a fraction of a failed segment's length
    """

    def __init__(self, region: float = FAILED_REGION_FRACTION) -> None:
        self.region = region
        self.segments: list[tuple[np.ndarray, np.ndarray]] = []

    def __bool__(self) -> bool:
        return bool(self.segments)

    def add(self, where: np.ndarray, subgoal: np.ndarray) -> None:
        """Remember that pursuing ``subgoal`` from ``where`` failed."""
        self.segments.append((np.array(where, dtype=float), np.array(subgoal, dtype=float)))

    def repeats(self, sources: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """:func:`repeats_failure` of ``sources -> targets`` against this episode's failures."""
        return repeats_failure(self.segments, sources, targets, self.region)


class FailureMemory:
    """Keep planners from repeating a segment that failed earlier in the episode.

    A follower records a segment that overran its budget; from then on no plan of that
    episode has a segment from near where it failed to near its target (a failed last
    segment, or direct plan, counts as never reaching the goal, so going straight stays
    the fallback).

    :param region: the repeat radius as a fraction of the failed segment's length: larger
        rules out more of the plans near a failure
    """

    def __init__(self, region: float = FAILED_REGION_FRACTION) -> None:
        if not region > 0:
            raise ValueError(f"FailureMemory's region must be > 0, got {region}")
        self.region = float(region)

    def new_episode(self) -> Failures:
        """An empty record for a new episode."""
        return Failures(self.region)
