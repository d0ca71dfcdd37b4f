"""The planning objectives (paper Eq. 3): plans scored by their segments' values, or by
the steps the policy needs for them, and the horizon a TDM is told for a segment."""

from __future__ import annotations

import numpy as np

AGGREGATES = ("sum", "min")


def steps_needed(values: np.ndarray, tolerance: float) -> int:
    """Fewest steps ``h`` that do (almost) as well as all of them: the smallest ``h`` with
    ``V(s, g, h) >= V(s, g, n) - tolerance``, from ``values`` = ``V(s, g, h)`` for
    ``h`` in ``1, ..., n``.

    A TDM is trained to be at its goal when its horizon runs out, not before: told the
    ``n`` steps left of a segment, it takes all of them. Told ``steps_needed`` (recomputed
    every step) it goes straight to the sub-goal.
    """
    good = np.asarray(values) >= values[-1] - tolerance
    return int(np.argmax(good)) + 1


def planning_objective(
    segment_values: np.ndarray,
    aggregate: str = "sum",
    subgoals: np.ndarray | None = None,
    prior_weight: float = 0.0,
    prior_mean: float | np.ndarray = 0.0,
    prior_std: float | np.ndarray = 1.0,
) -> np.ndarray:
    """Score of candidate plans from their segment values (paper Eq. 3).

    ``"sum"`` is Eq. 3: ``V(s, s_T, T) + sum_k V(s_kT, s_(k+1)T, T) + V(s_(K-1)T, g, T)``;
    ``"min"`` scores a plan by its worst segment (the reference code's variant). With
    ``prior_weight > 0`` the Gaussian log-density of the sub-goals (up to a constant)
    is added, ``-prior_weight / 2 * sum(((s_k - mean) / std)^2)`` (the reference code's
    latent prior term).

    :param segment_values: ``(n, K)`` values of each candidate's K segments
    :param aggregate: ``"sum"`` or ``"min"``
    :param subgoals: ``(n, K - 1, goal_dim)`` sub-goals (needed for the prior term)
    :param prior_weight: weight of the prior term
    :param prior_mean: mean of the prior
    :param prior_std: standard deviation of the prior
    :return: ``(n,)`` objective values
    """
    if aggregate == "sum":
        score = segment_values.sum(axis=1)
    elif aggregate == "min":
        score = segment_values.min(axis=1)
    else:
        raise ValueError(f"aggregate must be one of {AGGREGATES}, got {aggregate!r}")
    if prior_weight:
        if subgoals is None:
            raise ValueError("the prior term needs the sub-goals")
        z = (subgoals - prior_mean) / prior_std
        score = score - 0.5 * prior_weight * (z * z).sum(axis=(1, 2))
    return score


def plan_steps(chain_steps: np.ndarray, to_goal_steps: np.ndarray) -> np.ndarray:
    """Total steps of the plans made of each candidate's first ``k`` sub-goals.

    The step-count objective (Eq. 3 with every value read as steps): the plan with
    sub-goals ``s_1 .. s_k`` takes ``steps(s, s_1) + ... + steps(s_(k-1), s_k) +
    steps(s_k, g)``.

    :param chain_steps: ``(c, n)`` steps of ``s -> s_1``, ``s_1 -> s_2``, ..., ``s_(n-1) -> s_n``
    :param to_goal_steps: ``(c, n + 1)`` steps of ``s -> g`` (the direct plan),
        ``s_1 -> g``, ..., ``s_n -> g``
    :return: ``(c, n + 1)`` total steps of the plans with ``k = 0 .. n`` sub-goals
    """
    reach_subgoal = np.concatenate(
        [np.zeros((len(chain_steps), 1)), np.cumsum(chain_steps, axis=1)], axis=1
    )
    return reach_subgoal + to_goal_steps
