"""``PlanningWrapper``'s parts from the JSON of a benchmark's ``--planner-kwargs``.

The JSON maps a part to its arguments, each part optional:

- ``"cem"``, ``"graph"``, ``"paper"``: arguments of that planner preset
  (:func:`~sb3_ptp.planning.make_planner`), used where the script plans with it; a
  ``"start"`` may be a name (``"prior"``, ``"seen"``, ``"graph"``) or a mapping
  ``{"name": ..., **arguments}``;
- ``"space"``: :class:`~sb3_ptp.planning.SubgoalSpace` arguments, e.g.
  ``{"keep_near_seen": false}`` (on top of those the script sets);
- ``"follower"``: arguments of the planner's follower (:class:`SubgoalFollower`, or
  :class:`ScheduleFollower` for ``"paper"``), e.g. ``{"reach_rule": "stopped"}``;
- ``"value"``: arguments of the model's value adapter, e.g. ``{"reach": 0.5}`` for a TDM
  (:class:`~sb3_ptp.planning.TDMValue`) or ``{"reward": "sparse"}`` for HER;
- ``"failures"``: ``true``, ``false`` or the :class:`FailureMemory` region.

    --planner-kwargs '{"value": {"reach": 0.5}, "follower": {"budget_factor": 2.0}}'
"""

from __future__ import annotations

from typing import Any

from sb3_ptp.planning import (
    PRESETS,
    FailureMemory,
    Follower,
    ScheduleFollower,
    SubgoalFollower,
    SubgoalSpace,
    ValueAdapter,
    make_planner,
    make_value_adapter,
)

PARTS = (*PRESETS, "space", "follower", "value", "failures")


def check_parts(options: dict[str, Any]) -> None:
    """Refuse JSON options that name no part (e.g. an old ``PlanningWrapper`` argument).

    :raises ValueError: naming the unknown keys and the parts
    """
    if not isinstance(options, dict):
        raise ValueError(f"--planner-kwargs must be a JSON object, got {options!r}")
    unknown = sorted(set(options) - set(PARTS))
    if unknown:
        raise ValueError(
            f"--planner-kwargs: unknown part(s) {unknown}; the parts are {list(PARTS)} "
            '(e.g. \'{"value": {"reach": 0.5}}\')'
        )


def _follower(
    preset: str, arguments: dict[str, Any], planner_arguments: dict[str, Any], value: ValueAdapter
) -> Follower:
    """The follower ``preset``'s planner would make, with ``arguments`` on top."""
    if preset == "paper":  # the planner's T, as its own follower has it
        arguments = {"segment_steps": planner_arguments.get("segment_steps"), **arguments}
        return ScheduleFollower(**arguments)
    if preset == "graph" and not value.has_horizon:  # GraphPlanner.default_follower's rule
        arguments = {"reach_rule": "stopped", **arguments}
    return SubgoalFollower(**arguments)


def planner_parts(model: Any, options: dict[str, Any], preset: str, **space: Any) -> dict[str, Any]:
    """``PlanningWrapper`` keyword arguments for planning with ``preset`` (``"cem"``,
    ``"graph"`` or ``"paper"``) around ``model``, given the JSON ``options`` (module
    docstring); the parts the options leave out are the wrapper's defaults.

    :param space: ``SubgoalSpace`` arguments the script sets (seen states, validity);
        the options' ``"space"`` goes on top
    """
    check_parts(options)
    planner_arguments = dict(options.get(preset) or {})
    parts: dict[str, Any] = {
        # a planner, not a preset name: the wrapper would plan with "paper" instead of a
        # step planner for a value without step counts, under this evaluation's name
        "planner": make_planner({"name": preset, **planner_arguments}),
        "space": SubgoalSpace(**{**space, **(options.get("space") or {})}),
    }
    if "value" in options or "follower" in options:
        value = make_value_adapter(model, **(options.get("value") or {}))
        parts["value"] = value
        if "follower" in options:
            parts["follower"] = _follower(preset, options["follower"], planner_arguments, value)
    failures = options.get("failures", True)
    if not isinstance(failures, bool):
        failures = FailureMemory(region=float(failures))
    parts["failures"] = failures
    return parts
