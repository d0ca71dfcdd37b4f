"""Sub-goal planning with goal-conditioned values (paper Section 3, Eq. 3), as parts with
one job each: value adapters, a sub-goal space (optionally with a learned density of seen
states), planners (the paper's K x T CEM, CEM over the policy's step counts, graph
search), CEM starts, followers and a failure memory, composed by :class:`PlanningWrapper`
(docs/planning.md)."""

from sb3_ptp.planning.cem import CEM, CEMResult
from sb3_ptp.planning.coordinates import DensityCoordinates, SubgoalCoordinates
from sb3_ptp.planning.density import SubgoalDensity
from sb3_ptp.planning.density_callback import DensityCheckpointCallback
from sb3_ptp.planning.failures import FailureMemory, Failures, repeats_failure
from sb3_ptp.planning.follow import EpisodeState, Follower, ScheduleFollower, SubgoalFollower
from sb3_ptp.planning.graph import GraphSearch, all_pairs_shortest_paths, shortest_paths_from
from sb3_ptp.planning.objective import plan_steps, planning_objective, steps_needed
from sb3_ptp.planning.planners import (
    PRESETS,
    GraphPlanner,
    PaperCEM,
    Planner,
    StepCEM,
    make_planner,
)
from sb3_ptp.planning.plans import Plan, PlanStats
from sb3_ptp.planning.problem import PlanningProblem
from sb3_ptp.planning.space import SubgoalSpace, replay_buffer_states
from sb3_ptp.planning.starts import GraphStart, PriorStart, SeenStart, Start
from sb3_ptp.planning.support import SeenStates
from sb3_ptp.planning.values import (
    FunctionValue,
    HerValue,
    TDMValue,
    ValueAdapter,
    calibrated_tolerances,
    make_value_adapter,
    move_tolerances,
    sparse_reward_steps,
    spread_tolerances,
    tdm_steps,
)
from sb3_ptp.planning.wrapper import PlanningWrapper

__all__ = [
    "CEM",
    "PRESETS",
    "CEMResult",
    "DensityCheckpointCallback",
    "DensityCoordinates",
    "EpisodeState",
    "FailureMemory",
    "Failures",
    "Follower",
    "FunctionValue",
    "GraphPlanner",
    "GraphSearch",
    "GraphStart",
    "HerValue",
    "PaperCEM",
    "Plan",
    "PlanStats",
    "Planner",
    "PlanningProblem",
    "PlanningWrapper",
    "PriorStart",
    "ScheduleFollower",
    "SeenStart",
    "SeenStates",
    "Start",
    "StepCEM",
    "SubgoalCoordinates",
    "SubgoalDensity",
    "SubgoalFollower",
    "SubgoalSpace",
    "TDMValue",
    "ValueAdapter",
    "all_pairs_shortest_paths",
    "calibrated_tolerances",
    "make_planner",
    "make_value_adapter",
    "move_tolerances",
    "spread_tolerances",
    "plan_steps",
    "planning_objective",
    "repeats_failure",
    "replay_buffer_states",
    "shortest_paths_from",
    "sparse_reward_steps",
    "steps_needed",
    "tdm_steps",
]
