"""The :class:`~sb3_ptp.planning.wrapper.PlanningWrapper`'s option names and the checks of
how its options combine, made before anything is built (none of them needs the model)."""

from __future__ import annotations

AGGREGATES = ("sum", "min")
OBJECTIVES = ("steps", "value")
PLANNERS = ("cem", "graph")
CEM_STARTS = ("gaussian", "seen", "graph")
#: ``"steps"``: what a policy with a horizon input (TDM) is told while it pursues a target
POLICY_HORIZONS = ("budget", "estimate")
REACH_RULES = ("value", "stopped")


def _one_of(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")


def check_options(
    objective: str,
    planner: str,
    cem_start: str,
    aggregate: str,
    policy_horizon: str | None,
    reach_rule: str | None,
    snap_to_seen: bool,
    waypoint_steps: float | None,
    value_only: dict[str, object],
    reach_steps: float,
    budget_factor: float,
    horizon_tolerance: float,
    failed_region: float,
) -> None:
    """Raise ``ValueError`` naming the option for a bad value or a bad combination.

    :param value_only: the settings of ``objective="value"`` (Eq. 3's fixed segments),
        name -> value, None where not given
    """
    _one_of("objective", objective, OBJECTIVES)
    _one_of("planner", planner, PLANNERS)
    _one_of("cem_start", cem_start, CEM_STARTS)
    _one_of("aggregate", aggregate, AGGREGATES)
    if policy_horizon is not None:
        _one_of("policy_horizon", policy_horizon, POLICY_HORIZONS)
    if reach_rule is not None:
        _one_of("reach_rule", reach_rule, REACH_RULES)
    if planner == "graph" and objective != "steps":
        raise ValueError("planner='graph' plans by steps: use objective='steps'")
    if planner == "graph" and cem_start != "gaussian":
        raise ValueError("cem_start sets CEM's first population: use it with planner='cem'")
    if cem_start == "graph" and objective != "steps":
        raise ValueError("cem_start='graph' starts from a path by steps: use objective='steps'")
    if planner == "graph" and snap_to_seen:
        raise ValueError(
            "snap_to_seen moves CEM's sub-goals onto seen states, which the graph's nodes "
            "are already: use it with planner='cem'"
        )
    if planner == "cem" and cem_start != "graph" and waypoint_steps is not None:
        raise ValueError(
            "waypoint_steps weighs the graph's waypoints: use it with planner='graph' "
            "(or cem_start='graph')"
        )
    if objective == "value" and policy_horizon is not None:
        raise ValueError(
            "policy_horizon belongs to objective='steps'; objective='value' tells the steps "
            "left of its fixed segments (or, with adaptive_horizon, the steps needed)"
        )
    given = sorted(name for name, setting in value_only.items() if setting is not None)
    if objective == "steps" and given:
        raise ValueError(
            f"{', '.join(given)} belong to objective='value' (Eq. 3 with fixed segments); "
            "objective='steps' chooses sub-goal counts and ends segments at sub-goals"
        )
    if not reach_steps >= 1:
        raise ValueError(f"reach_steps must be >= 1, got {reach_steps}")
    if not budget_factor >= 1:
        raise ValueError(f"budget_factor must be >= 1, got {budget_factor}")
    if not horizon_tolerance >= 0:
        raise ValueError(f"horizon_tolerance must be >= 0, got {horizon_tolerance}")
    if not failed_region > 0:
        raise ValueError(f"failed_region must be > 0, got {failed_region}")
