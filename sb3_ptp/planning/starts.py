"""Where CEM's first population comes from: a strategy object given to a CEM planner.

- :class:`PriorStart`: CEM's own start, uniform over the sub-goal space's bounds, or
  ``N(mean, std^2)`` where it has none (a VAE's latent prior), then the previous plan's
  sub-goals as the warm start of each replanning.
- :class:`SeenStart`: every sub-goal of the first population drawn from the seen states,
  for a latent space whose images lie on a thin sheet that the prior's draws miss.
- :class:`GraphStart`: centred on the shortest path of a graph over the seen states, with
  the nodes' spacing as the spread; CEM then refines the graph's plan.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sb3_ptp.planning.failures import Failures
from sb3_ptp.planning.graph import GraphSearch, graph_over_seen_states, median_spacing

if TYPE_CHECKING:
    from sb3_ptp.planning.problem import PlanningProblem

#: CEM's first spread around 0 for an unbounded sub-goal space with a projection (a VAE's
#: latent space: the paper's N(0, 1.5^2 I))
LATENT_INIT_STD = 1.5
#: seen states kept (drawn uniformly from the distinct ones) for :class:`SeenStart`
SEED_STATES = 5000


def seen_spacing(problem: PlanningProblem, n_states: int, seed: int) -> float:
    """The median distance from each of ``n_states`` distinct seen goals drawn at random
    (projected as sub-goals are) to its nearest other: how far apart the data lie."""
    seen = np.unique(np.asarray(problem.space.seen_states["achieved_goal"], dtype=float), axis=0)
    rng = np.random.default_rng(seed)
    goals = seen[rng.choice(len(seen), min(n_states, len(seen)), replace=False)]
    return median_spacing(problem.space.project_points(goals))


@dataclass
class Start:
    """How one CEM run starts: its first mean (flat, or None: CEM's own first draw), the
    spread around it (None: CEM's prior spread) and its first candidates (None: draws)."""

    mean: np.ndarray | None = None
    std: float | np.ndarray | None = None
    population: np.ndarray | None = None


class PriorStart:
    """CEM's own first population, warm-started from the previous plan.

    :param mean: centre of the Gaussian where the sub-goal space has no bounds (a VAE's
        latent prior: ``vae.prior_mean``)
    :param std: its spread, and that of every warm start (default: a quarter of the
        bounds' width; without bounds :data:`LATENT_INIT_STD` with a projection, else an
        error)

    In a space with a density both are unused: CEM searches the density's base space from
    its ``N(0, I)`` (:class:`~sb3_ptp.planning.coordinates.DensityCoordinates`), and every
    start given in sub-goal space is mapped there.
    """

    #: whether the start needs the policy's step counts
    needs_steps = False

    def __init__(
        self, mean: float | np.ndarray = 0.0, std: float | np.ndarray | None = None
    ) -> None:
        self.mean = mean
        self.std = std

    def bind(self, problem: PlanningProblem, seed: int) -> None:
        """Check the prior against the problem's goals and fill in its spread."""
        for name, setting in (("mean", self.mean), ("std", self.std)):
            size = np.size(setting)
            if setting is not None and (np.ndim(setting) > 1 or size not in (1, problem.goal_dim)):
                raise ValueError(
                    f"{type(self).__name__}'s {name} has {size} values for goals of "
                    f"{problem.goal_dim} dimensions (a VAE prior whose latent size does not "
                    "match the policy's goals?)"
                )
        # a density's base space is searched from N(0, I) (DensityCoordinates)
        if self.std is None and not problem.space.bounded and problem.space.density is None:
            if problem.space.project is None:
                raise ValueError(
                    "the sub-goal space is unbounded and there are no seen states to take "
                    "bounds from: give SubgoalSpace(low=..., high=...), seen states, or the "
                    "spread of CEM's Gaussian, PriorStart(std=...)"
                )
            self.std = LATENT_INIT_STD

    def start(
        self,
        problem: PlanningProblem,
        observation: dict[str, np.ndarray],
        n_subgoals: int,
        warm_start: np.ndarray | None,
        direct_steps: float,
        failures: Failures | None,
        population_size: int,
    ) -> Start:
        """The start of one CEM run over ``n_subgoals`` sub-goals (``warm_start``: the
        previous plan's, ``(n_subgoals, goal_dim)``, or None)."""
        return Start(mean=None if warm_start is None else warm_start.reshape(-1))


class SeenStart(PriorStart):
    """Every sub-goal of CEM's first population drawn from the seen states (projected as
    every candidate is), for a latent space whose images lie on a thin sheet that the
    prior's draws miss and project onto one useless point (docs/vae.md)."""

    def bind(self, problem: PlanningProblem, seed: int) -> None:
        super().bind(problem, seed)
        seen = problem.space.seen_states
        if seen is None:
            raise ValueError(
                "SeenStart draws CEM's first sub-goals from seen states: the model has no "
                "filled replay buffer, so give SubgoalSpace(seen_states=...)"
            )
        self._rng = np.random.default_rng(seed)
        states = np.unique(np.asarray(seen["achieved_goal"], dtype=float), axis=0)
        if len(states) > SEED_STATES:
            states = states[self._rng.choice(len(states), SEED_STATES, replace=False)]
        self.states = states

    def start(
        self,
        problem: PlanningProblem,
        observation: dict[str, np.ndarray],
        n_subgoals: int,
        warm_start: np.ndarray | None,
        direct_steps: float,
        failures: Failures | None,
        population_size: int,
    ) -> Start:
        start = super().start(
            problem, observation, n_subgoals, warm_start, direct_steps, failures, population_size
        )
        drawn = self.states[self._rng.integers(len(self.states), size=population_size * n_subgoals)]
        start.population = drawn.reshape(-1, n_subgoals * problem.goal_dim)
        return start


class GraphStart(PriorStart):
    """CEM centred on the shortest path of a graph over the seen states (SoRB), thinned to
    the plan's sub-goal count, in place of the previous plan's warm start; the path is
    itself scored, so CEM never keeps a plan its objective scores worse than the graph's.
    Its spread is the seen states' own local spacing (:func:`seen_spacing`), not the
    nodes': nodes spread over the data lie farther apart than the data do, and a wider
    search leaves the thin sheet of a VAE's latents, where a projection no longer brings
    candidates back and the value's counts are too optimistic (docs/vae.md).

    :param n_nodes: nodes drawn from the seen states
    :param nodes: how: ``"centred"``, ``"spread"`` or ``"uniform"`` (:class:`GraphSearch`)
    :param waypoint_steps: steps every waypoint costs on top of the value's count
        (default: :func:`~sb3_ptp.planning.graph.default_waypoint_steps`)
    """

    needs_steps = True

    def __init__(
        self,
        n_nodes: int = 300,
        nodes: str = "centred",
        waypoint_steps: float | None = None,
        mean: float | np.ndarray = 0.0,
        std: float | np.ndarray | None = None,
    ) -> None:
        super().__init__(mean, std)
        self.n_nodes = n_nodes
        self.nodes = nodes
        self.waypoint_steps = waypoint_steps
        self.graph: GraphSearch | None = None

    def bind(self, problem: PlanningProblem, seed: int) -> None:
        super().bind(problem, seed)
        self.graph = graph_over_seen_states(
            problem, self.n_nodes, self.nodes, self.waypoint_steps, seed
        )
        self.spacing = seen_spacing(problem, self.n_nodes, seed)

    def start(
        self,
        problem: PlanningProblem,
        observation: dict[str, np.ndarray],
        n_subgoals: int,
        warm_start: np.ndarray | None,
        direct_steps: float,
        failures: Failures | None,
        population_size: int,
    ) -> Start:
        cut = failures.repeats if failures else None
        path = self.graph.search(observation, direct_steps, cut)[0]
        if len(path) > n_subgoals:  # evenly spaced waypoints, the last one kept
            spacing = len(path) / n_subgoals
            keep = len(path) - 1 - np.arange(n_subgoals) * spacing
            path = path[np.round(keep).astype(int)[::-1]]
        padding = np.broadcast_to(observation["desired_goal"], (n_subgoals, problem.goal_dim))
        mean = np.concatenate([path, padding])[:n_subgoals]
        return Start(mean=mean.reshape(-1), std=self.spacing)
