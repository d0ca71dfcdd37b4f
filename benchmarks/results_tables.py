"""Tables of docs/results.md and the README made from their result files (:mod:`doc_tables`),
and the pointmass learning table that docs/benchmarks.md and docs/tdm.md show too.

Every cell is read from ``benchmarks/results/``: the benchmark scripts' JSON (through
:func:`table_format.checkpoint_scores`) and the experiment runner's ``evaluations.csv``
(through :func:`sb3_ptp.experiments.plots.read_curves`). A table is a list of rows, each a
label and its cells; a cell names the file and the evaluation it reads.
``.venv/bin/python benchmarks/doc_tables.py`` rewrites them all.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from doc_tables import DocTable
from final_positions import region
from table_format import (
    RESULTS,
    checkpoint_scores,
    kilo,
    load,
    markdown,
    mean_number,
    mean_rate,
    mean_rates,
    numbers,
    rates,
    seeds_of,
)

from sb3_ptp.experiments.plots import read_curves

#: a table's style: each seed's value ("40 / 0 / 35%") or the mean and then the seeds'
#: values ("25% (40 / 0 / 35)")
SEEDS, MEAN = "seeds", "mean"


# --- cells: one evaluation's per-seed values, formatted ---------------------------------


def formatted(values: Sequence[float | None], rate: bool, style: str) -> str:
    """``values`` as a cell of a table in ``style`` (:data:`SEEDS` or :data:`MEAN`)."""
    if rate:
        return rates(values) if style == SEEDS else mean_rates(values)
    return numbers(values) if style == SEEDS else mean_number(values)


@dataclass(frozen=True)
class Bench:
    """One evaluation of the benchmark scripts' JSON ``files``: each seed's ``key``."""

    files: tuple[str, ...]
    evaluation: str
    steps: int
    key: str = "success_rate"

    def values(self, root: Path) -> list[float | None]:
        """The seeds' values in seed order (``None`` where a seed has none)."""
        scores = checkpoint_scores([root / name for name in self.files])
        seeds = seeds_of(scores, self.evaluation, self.steps)
        return [seeds[seed].get(self.key) for seed in sorted(seeds)]

    def text(self, root: Path, style: str) -> str:
        return formatted(self.values(root), self.key.startswith("success"), style)


@dataclass(frozen=True)
class Planned:
    """One task and evaluation of ``planner_comparison.py`` JSON ``files``: each seed's
    success."""

    files: tuple[str, ...]
    learner: str
    task: str
    evaluation: str
    steps: int = 40_000

    def values(self, root: Path) -> list[float | None]:
        """The seeds' success rates in seed order."""
        cells = checkpoint_scores([root / name for name in self.files])
        seeds = cells[(self.learner, f"{self.task}/{self.evaluation}", self.steps)]
        return [seeds[seed]["success_rate"] for seed in sorted(seeds)]

    def text(self, root: Path, style: str) -> str:
        return formatted(self.values(root), True, style)


@dataclass(frozen=True)
class Grid:
    """One curve of the experiment runner's CSVs under ``root / folder``: each seed's
    ``metric`` at ``steps``. ``label`` is the runner's: the evaluation, or
    ``learner/evaluation`` where several learners run it."""

    folder: str
    experiment: str
    label: str
    steps: int
    metric: str = "success_final"
    seeds: tuple[int, ...] | None = None

    def _curve(self, root: Path, metric: str) -> dict[int, dict[int, float]] | None:
        for (_, label), seeds in read_curves(root / self.folder, self.experiment, metric).items():
            if label == self.label:
                return seeds
        return None

    def values(self, root: Path) -> list[float | None]:
        """The seeds' values in seed order (``None`` where a seed has none, as a step
        count where no episode succeeded)."""
        runs = self._curve(root, "success_final")
        if runs is None:
            raise KeyError(f"no curve {self.label!r} in {root / self.folder / self.experiment}")
        found = self._curve(root, self.metric) or {}
        seeds = [seed for seed in sorted(runs) if self.steps in runs[seed]]
        chosen = seeds if self.seeds is None else [s for s in seeds if s in self.seeds]
        return [found.get(seed, {}).get(self.steps) for seed in chosen]

    def text(self, root: Path, style: str) -> str:
        return formatted(self.values(root), self.metric.startswith("success"), style)


@dataclass(frozen=True)
class Both:
    """A success and a final distance of one seed: ``100% (0.06)``."""

    success: Grid
    distance: Grid

    def text(self, root: Path, style: str) -> str:
        (rate,), (distance,) = self.success.values(root), self.distance.values(root)
        return f"{100 * rate:.0f}% ({distance:.2f})"


@dataclass(frozen=True)
class Several:
    """Several evaluations of one seed in one cell, in order: ``10 / 35%``."""

    cells: tuple[Grid, ...]

    def text(self, root: Path, style: str) -> str:
        return rates([value for cell in self.cells for value in cell.values(root)])


@dataclass(frozen=True)
class Text:
    """A cell of plain text: a setting's name."""

    value: str

    def text(self, root: Path, style: str) -> str:
        return self.value


Cell = Bench | Planned | Grid | Both | Several | Text
Row = tuple[str, Sequence[Cell | None]]


def table_rows(header: Sequence[str], rows: Sequence[Row], style: str, root: Path) -> list[str]:
    """The table of ``rows`` (a label and its cells, ``None`` for an empty one)."""
    body = [
        [label, *("" if c is None else c.text(root, style) for c in cells)] for label, cells in rows
    ]
    return markdown(header, body)


# --- claim 1: pointmass from state, learning -------------------------------------------

#: each learner alone, 20k-100k; the paper's planner (K = 4, T = 25) with the validity
#: check at 20k and 40k; the same with the adaptive horizon, 20k-100k
POINTMASS = (
    "pointmass_learning_100k_tdm_long.json",
    "pointmass_learning_100k_tdm_long_seed2.json",
    "pointmass_learning_100k_tdm_short.json",
    "pointmass_learning_100k_tdm_short_seed2.json",
    "pointmass_learning_100k_td3_her.json",
    "pointmass_learning_100k_td3_her_seed1.json",
    "pointmass_learning_100k_td3_her_seed2.json",
    "pointmass_learning_tdm_short.json",
    "pointmass_planning_20k_seed0.json",
    "pointmass_planning_20k_seed1.json",
    "pointmass_planning_40k_seed0.json",
    "pointmass_planning_40k_seed1.json",
    "pointmass_planning_40k_seed2.json",
    "pointmass_planning_60k.json",
    "pointmass_planning_80k_100k.json",
)
POINTMASS_STEPS = (20_000, 40_000, 60_000, 80_000, 100_000)
#: the commits whose planner measured Planning TDM on the pointmass
POINTMASS_PLANNER = "tuning set; planner of commits 2047a54 to 6e90ea5"
LEARNERS = (
    ("MF TDM long", "mf_tdm_long"),
    ("MF TDM short", "mf_tdm_short"),
    ("TD3+HER", "td3_her"),
)


def pointmass_measured(root: Path) -> set[tuple[str, int]]:
    """The (evaluation, env steps) that the pointmass learning files hold."""
    return {(name, steps) for _, name, steps in checkpoint_scores([root / n for n in POINTMASS])}


def glance_rows(
    root: Path = RESULTS, steps: Sequence[int] = (20_000, 40_000, 60_000, 100_000)
) -> list[str]:
    """Per checkpoint, each method's mean success; Planning TDM with the paper's fixed
    segments where it was measured, else with the adaptive horizon."""
    measured = pointmass_measured(root)

    def mean(evaluation: str, step: int) -> str:
        return mean_rate(Bench(POINTMASS, evaluation, step).values(root))

    body = []
    for step in steps:
        if ("planning_tdm_valid", step) in measured:
            planned = mean("planning_tdm_valid", step)
        else:
            planned = mean("planning_tdm_valid_adaptive", step) + " (adaptive horizon)"
        body.append([kilo(step), planned, *(mean(e, step) for _, e in LEARNERS)])
    header = ["env steps", f"Planning TDM, validity check ({POINTMASS_PLANNER})"]
    return markdown(header + [name for name, _ in LEARNERS], body)


def learning_rows(root: Path = RESULTS) -> list[str]:
    """Per method and checkpoint, the mean success and each seed's; the steps to success
    over the oracle's at 40k: the pointmass learning table, wherever the docs show it."""
    methods = [
        ("Planning TDM, validity check, K = 4, T = 25", "planning_tdm_valid"),
        ("Planning TDM, validity check, adaptive horizon", "planning_tdm_valid_adaptive"),
        *LEARNERS,
    ]
    measured = pointmass_measured(root)
    rows = []
    for label, evaluation in methods:
        cells = [Bench(POINTMASS, evaluation, step) for step in POINTMASS_STEPS]
        cells.append(Bench(POINTMASS, evaluation, 40_000, "steps_to_success_over_oracle"))
        rows.append((label, [c if (evaluation, c.steps) in measured else None for c in cells]))
    header = [f"method ({POINTMASS_PLANNER})", *(kilo(s) for s in POINTMASS_STEPS)]
    return table_rows([*header, "steps / oracle's at 40k"], rows, MEAN, root)


#: the planners around each policy at 40k: (policy, learner, files of alone, CEM, graph)
PLANNERS_40K = (
    (
        "SB3 TD3+HER",
        "td3_her",
        ("planner_comparison_td3_her_40k.json",),
        ("planner_comparison_td3_her_40k_seg12.json",),
        ("planner_comparison_td3_her_40k_graph_lead.json",),
    ),
    (
        "SB3 SAC+HER",
        "sac_her",
        ("planner_comparison_sac_her_40k.json",),
        ("planner_comparison_sac_her_40k_seg12.json",),
        ("planner_comparison_sac_her_40k_graph_lead.json",),
    ),
    (
        "TDM",
        "tdm_short",
        ("planner_comparison_tdm_short_40k.json",),
        tuple(f"planner_comparison_tdm_short_40k_budget_s{seed}.json" for seed in range(3)),
        tuple(f"planner_comparison_tdm_short_40k_budget_s{seed}.json" for seed in range(3)),
    ),
)


def planners_rows(root: Path = RESULTS) -> list[str]:
    """Each policy alone and with each planner at 40k on both tasks, per seed."""
    rows = [
        (
            f"{policy}, {task_label}",
            [
                Planned(alone, learner, task, "alone"),
                Planned(cem, learner, task, "cem"),
                Planned(graph, learner, task, "graph"),
            ],
        )
        for policy, learner, alone, cem, graph in PLANNERS_40K
        for task_label, task in (("test task", "test"), ("long family", "long"))
    ]
    header = [
        "policy at 40k, 100 episodes (tuning set; planners of commits 3b39e59 to 2636a13)",
        "alone",
        "CEM",
        "graph search",
    ]
    return table_rows(header, rows, SEEDS, root)


# --- claim 2: MPC ---------------------------------------------------------------------

FIG1 = ("runs_fig1", "pointmass_fig1")
FIG1_PLANNER = "tuning set; planner of commits e395239 and 3575171"


def mpc_rows(root: Path = RESULTS) -> list[str]:
    """MPC's success at the end and at any step and its final distance, per seed."""
    steps = (10_000, 20_000, 30_000, 40_000)
    rows = [
        (label, [Grid(*FIG1, "mpc", step, metric) for step in steps])
        for label, metric in (
            ("success at the end", "success_final"),
            ("success at any step", "success_any"),
            ("final distance", "final_distance"),
        )
    ]
    return table_rows(["MPC, seeds 0 / 1 / 2", *(kilo(s) for s in steps)], rows, SEEDS, root)


#: (label, run folder prefix, evaluation) of the final-positions trace
ENDS = (
    ("MPC, learned ensemble", "mpc/", "mpc"),
    ("MF TDM short", "tdm/", "mf_tdm_short"),
    ("TD3+HER", "td3_her/", "td3_her"),
    (f"Planning TDM, validity check ({FIG1_PLANNER})", "tdm/", "planning_tdm_valid"),
    ("MPC, true dynamics, horizon 15", "true dynamics", "mpc_horizon15"),
    ("MPC, true dynamics, horizon 50", "true dynamics", "mpc_horizon50"),
)


def near_the_bar(position: Sequence[float], within: float = 0.3) -> bool:
    """Whether a point ends under the bar (inside the U) within ``within`` of its underside."""
    return region(position) == "under the bar" and position[1] >= -within


def final_positions_rows(root: Path = RESULTS) -> list[str]:
    """Where each method's 40k test episodes end, per seed (``final_positions.py``)."""
    rows = load(root / "pointmass_fig1_final_positions.json")["rows"]
    body = []
    for label, prefix, evaluation in ENDS:
        runs = [r for r in rows if r["run"].startswith(prefix) and r["evaluation"] == evaluation]
        runs.sort(key=lambda r: r["run"])
        near = [sum(near_the_bar(p) for p in r["end_positions"]) for r in runs]
        body.append(
            [
                label,
                " / ".join(str(r["ends"]["under the bar"]) for r in runs),
                " / ".join(map(str, near)),
                " / ".join(str(r["ends"]["above the bar"]) for r in runs),
                rates([r["success_final"] for r in runs]),
            ]
        )
    header = [
        "40k models, episodes per seed: 20 (true dynamics: 10)",
        "ends under the bar",
        "of those, within 0.3 of it",
        "ends above the bar",
        "success",
    ]
    return markdown(header, body)


# --- claim 3: without the state penalty ---------------------------------------------

PAPER_40K = ("pointmass_learning_tdm_short.json",)
BUDGET = tuple(f"planner_comparison_tdm_short_40k_budget_s{seed}.json" for seed in range(3))
STATE_PENALTY: list[Row] = [
    (
        "the paper's planner, K = 4, T = 25, dense reward (planner of commit 2047a54)",
        [Bench(PAPER_40K, "planning_tdm", 40_000), Bench(PAPER_40K, "planning_tdm_valid", 40_000)],
    ),
    (
        "the same in the runner's grid, 20 episodes (planner of commits e395239 and 3575171)",
        [Grid(*FIG1, "planning_tdm", 40_000), Grid(*FIG1, "planning_tdm_valid", 40_000)],
    ),
    *(
        (
            f"the package's CEM planner, sparse reward, {task} (planner of commit 3b39e59)",
            [
                Planned(BUDGET, "tdm_short", key, "cem"),
                Planned(BUDGET, "tdm_short", key, "cem_valid"),
            ],
        )
        for task, key in (("test task", "test"), ("long-horizon family", "long"))
    ),
]


def state_penalty_rows(root: Path = RESULTS) -> list[str]:
    """Each planner around the 40k TDMs without and with the validity check, per seed."""
    header = ["planner around the 40k TDMs (tuning set)", "without the validity check", "with it"]
    return table_rows(header, STATE_PENALTY, SEEDS, root)


# --- claim 4: push and reach --------------------------------------------------------

SAWYER = ("runs_sawyer", "sawyer_fig1")
SAWYER_STEPS = (100_000, 200_000, 300_000, 400_000, 500_000)
SAWYER_GRID = (
    ("Planning TDM, K = 4, T = 25", "planning_tdm", "success_final"),
    ("MF TDM short", "mf_tdm_short", "success_final"),
    ("MF TDM short, at any step", "mf_tdm_short", "success_any"),
    ("MF TDM long", "mf_tdm_long", "success_final"),
    ("TD3+HER", "td3_her", "success_final"),
    ("TD3+HER planned", "planning_td3_her", "success_final"),
    ("MPC", "mpc", "success_final"),
)


def sawyer_grid_rows(root: Path = RESULTS) -> list[str]:
    """Each evaluation of the push-and-reach grid per checkpoint: mean and seeds."""
    rows = [
        (label, [Grid(*SAWYER, curve, step, metric) for step in SAWYER_STEPS])
        for label, curve, metric in SAWYER_GRID
    ]
    header = ["3 seeds, 50 episodes (tuning set; planners of commits 53f32fe to c1ff5a8)"]
    return table_rows(header + [kilo(s) for s in SAWYER_STEPS], rows, MEAN, root)


def benches(file: str, steps: int, *evaluations: str | None) -> list[Bench | None]:
    """One cell per evaluation of ``file`` at ``steps`` (``None``: an empty cell)."""
    return [None if e is None else Bench((file,), e, steps) for e in evaluations]


SAWYER_SCRIPTS: list[Row] = [
    (
        "TDM, dense reward, 500k (planner of commit 6e90ea5)",
        benches(
            "sawyer_final_500k_tdm_short.json", 500_000, "mf_tdm_short", "planning_tdm", None, None
        ),
    ),
    (
        "SB3 TD3+HER, sparse reward, 500k (planners of commit 9179570)",
        benches(
            "sawyer_sparse_planners_500k_td3_her.json", 500_000, "td3_her", None, "cem", "graph"
        ),
    ),
    (
        "SB3 SAC+HER, sparse reward, 250k (planners of commit 8ae04e6)",
        benches("sawyer_sparse_planners_250k_sac_her.json", 250_000, "td3_her", None)
        + benches(
            "sawyer_sparse_planners_250k_sac_her_buffer_prefix.json", 250_000, "cem", "graph"
        ),
    ),
    (
        "SB3 SAC+HER, sparse reward, 500k (planners of commit 8475d2a)",
        benches(
            "sawyer_sparse_planners_500k_sac_her.json", 500_000, "td3_her", None, "cem", "graph"
        ),
    ),
]


def sawyer_scripts_rows(root: Path = RESULTS) -> list[str]:
    """The benchmark scripts' push-and-reach runs: each learner alone and planned."""
    header = [
        "seed 0, 50 episodes (tuning set)",
        "alone",
        "the paper's planner",
        "CEM",
        "graph search",
    ]
    return table_rows(header, SAWYER_SCRIPTS, SEEDS, root)


# --- claim 5: image pointmass, true-state reward ------------------------------------

#: each seed's evaluations on the latents of the Eq. 5 VAE and of the VAE without it
WITH_EQ5 = (
    "ptp_dyn1_state_tdm_short_s0.json",
    "ptp_dyn1_state_tdm_short_s0_ptp_graph.json",
    "ptp_dyn1_state_tdm_short_s0_ptp_prior.json",
    "ptp_dyn1_state_tdm_short_s1.json",
    "ptp_dyn1_state_tdm_short_s2_same_tdm.json",
    "ptp_dyn1_state_tdm_short_s2_ptp_prior.json",
    "ptp_dyn1_state_tdm_short_s2_ptp_graph.json",
    *(f"ptp_dyn1_state_tdm_short_s{seed}_ptp_prior_no_projection.json" for seed in range(3)),
)
WITHOUT_EQ5 = tuple(
    f"ptp_dyn0_state_tdm_short_s{seed}{part}.json"
    for seed in range(3)
    for part in ("", "_ptp_graph", "_ptp_prior")
) + tuple(f"ptp_dyn0_state_tdm_short_s{seed}_ptp_prior_no_projection.json" for seed in range(3))
OTHER_VAE = (
    "ptp_dyn1_state_tdm_long_100k_100ep_s01.json",
    "ptp_dyn1_state_tdm_long_100k_100ep_s2.json",
    "ptp_dyn1_state_td3_her_100k_100ep_s01.json",
    "ptp_dyn1_state_td3_her_100k_100ep_s2.json",
)
IMAGE_PLANNERS = (
    ("PTP: CEM from the latent prior, projected", "ptp_calibrated"),
    ("the same without projection", "no_projection_calibrated"),
    ("PTP: CEM from the graph's path, projected", "ptp_graph_calibrated"),
    ("the same without projection", "graph_start_no_projection_calibrated"),
    ("graph search over the buffer's latents, projected", "graph_calibrated"),
    ("MF TDM short", "mf_tdm_short"),
)
IMAGE: list[Row] = [
    *(
        (label, [Bench(WITH_EQ5, e, 100_000), Bench(WITHOUT_EQ5, e, 100_000)])
        for label, e in IMAGE_PLANNERS
    ),
    ("MF TDM long (another Eq. 5 VAE)", [Bench(OTHER_VAE, "mf_tdm_long", 100_000), None]),
    ("TD3+HER (another Eq. 5 VAE)", [Bench(OTHER_VAE, "td3_her", 100_000), None]),
    (
        "TD3+HER planned by value, projected (another Eq. 5 VAE; planner of commit 1fff5f4)",
        [Bench(OTHER_VAE, "ptp_value", 100_000), None],
    ),
]


#: the flow measurements: one TDM a seed on the flow measurements' VAE, each planner on
#: it; ``(label, file of seed {seed}, evaluation)``
FLOW_IMAGE = "ptp_dyn1_state_tdm_short_s{seed}_flow"
FLOW_PLANNERS = (
    (
        "PTP: CEM through a flow of the buffer's latents (the flow's check)",
        FLOW_IMAGE,
        "ptp_flow_calibrated",
    ),
    ("PTP: CEM from the latent prior, projected", FLOW_IMAGE, "ptp_calibrated"),
    (
        "PTP: CEM from the graph's path, projected, spread by the graph nodes' spacing "
        "(commit f0dcc2e)",
        FLOW_IMAGE,
        "ptp_graph_calibrated",
    ),
    (
        "the same, spread by the seen states' spacing",
        FLOW_IMAGE + "_ptp_graph",
        "ptp_graph_calibrated",
    ),
    (
        "graph search over the buffer's latents, projected",
        FLOW_IMAGE + "_graph",
        "graph_calibrated",
    ),
)


def image_flow_rows(root: Path = RESULTS) -> list[str]:
    """Flow-prior PTP against prior PTP, graph-started PTP and graph search on the same
    TDMs and episodes (each row from its own files: a re-evaluation of a cell is a row of
    its own), with each seed's mean milliseconds a plan where recorded."""
    body, measured = [], set()
    for label, family, evaluation in FLOW_PLANNERS:
        paths = [root / f"{family.format(seed=seed)}.json" for seed in range(3)]
        cells = seeds_of(checkpoint_scores([p for p in paths if p.exists()]), evaluation, 100_000)
        seeds = sorted(cells)
        measured.update(seeds)
        plan_ms = [cells[seed].get("plan_ms") for seed in seeds]
        body.append(
            [
                label,
                " / ".join(str(seed) for seed in seeds),
                rates([cells[seed]["success_rate"] for seed in seeds]),
                numbers(plan_ms) if any(ms is not None for ms in plan_ms) else "not recorded",
            ]
        )
    header = [
        "100k env steps, 100 test episodes (tuning set)",
        "seeds",
        "success",
        "ms a plan (timed beside other jobs)",
    ]
    return markdown(header, body)


def image_rows(root: Path = RESULTS) -> list[str]:
    """Each planner on the latent TDMs with and without Eq. 5, and the baselines."""
    header = [
        "100k, 100 episodes (tuning set; planners of commits caecb32 to 3d149c9)",
        "with Eq. 5, seeds 0 / 1 / 2",
        "without Eq. 5",
    ]
    return table_rows(header, IMAGE, SEEDS, root)


def dynamics_weight_rows(root: Path = RESULTS) -> list[str]:
    """Per weight of Eq. 5: how the latent L1 distance ranks pairs by their true steps,
    the median distance of pairs far apart, the KL term and the held-out loss."""
    weights = load(root / "vae_dynamics_weight.json")["weights"]
    body = [
        [
            weight,
            f"{run['latent_l1']['spearman_vs_true_steps']:.2f}",
            f"{run['latent_l1']['median_by_true_steps']['51-1000']:.2f}",
            f"{run['held_out']['kl']:.2f}",
            f"{run['held_out']['loss']:.0f}",
        ]
        for weight, run in weights.items()
    ]
    header = [
        "weight of Eq. 5",
        "rank correlation of latent L1 with true steps",
        "median latent L1, pairs 51+ steps apart",
        "held-out KL (nats)",
        "held-out loss",
    ]
    return markdown(header, body)


def runner_grid_rows(
    folder: str, experiment: str, labels: Sequence[tuple[str, str]], commits: str, root: Path
) -> list[str]:
    """A Figure 2 grid's curves (``labels``: row label and runner curve) at 25k-100k,
    mean and seeds; ``commits``: whose planners measured them."""
    steps = (25_000, 50_000, 75_000, 100_000)
    rows = [(label, [Grid(folder, experiment, curve, s) for s in steps]) for label, curve in labels]
    header = [f"3 seeds, 20 episodes (tuning set; planners of commits {commits})"]
    return table_rows(header + [kilo(s) for s in steps], rows, MEAN, root)


FIG2_CURVES = (
    ("PTP: CEM from the latent prior, projected", "tdm/ptp"),
    ("the same without projection", "planning_no_projection"),
    ("PTP: CEM from the graph's path, projected", "ptp_graph"),
    ("the same without projection", "graph_start_no_projection"),
    ("graph search, default tolerances", "graph_latent"),
    ("graph search, calibrated tolerances", "graph_latent_calibrated"),
    ("MF TDM short", "mf_tdm_short"),
    ("TD3+HER", "td3_her"),
    ("TD3+HER planned by value, projected", "td3_her/ptp"),
)


def fig2_rows(root: Path = RESULTS) -> list[str]:
    """The runner's ``pointmass_fig2`` grid (Eq. 5 at weight 1): mean and seeds."""
    return runner_grid_rows("runs_fig2", "pointmass_fig2", FIG2_CURVES, "2ba5e9e to 012d2c9", root)


def fig2_no_dynamics_rows(root: Path = RESULTS) -> list[str]:
    """The runner's ``pointmass_fig2_no_dynamics`` grid (Eq. 5 at weight 0)."""
    return runner_grid_rows(
        "runs_fig2", "pointmass_fig2_no_dynamics", FIG2_CURVES, "a962e4f to 618d4a6", root
    )


# --- claim 6: image pointmass, latent reward ---------------------------------------

LATENT = (
    "ptp_dyn1_latent_tdm_short_s0.json",
    "ptp_dyn1_latent_tdm_short_s1.json",
    "ptp_dyn1_latent_tdm_short_s2.json",
    "ptp_dyn1_latent_tdm_short_s2_ptp_graph.json",
    "ptp_dyn1_latent_tdm_short_s2_ptp_graph_no_projection.json",
    "ptp_dyn1_latent_tdm_long_s0.json",
    "ptp_dyn1_latent_tdm_long_s1.json",
    "ptp_dyn1_latent_tdm_long_s2.json",
    "ptp_dyn1_latent_td3_her_s0.json",
    "ptp_dyn1_latent_td3_her_s1.json",
    "ptp_dyn1_latent_td3_her_s2.json",
)
LATENT_EVALUATIONS = (
    ("MF TDM short", "mf_tdm_short"),
    ("graph search, calibrated", "graph_calibrated"),
    ("PTP: CEM from the latent prior, projected", "ptp_calibrated"),
    ("PTP: CEM from the graph's path, projected", "ptp_graph_calibrated"),
    ("the same without projection", "graph_start_no_projection_calibrated"),
    ("MF TDM long", "mf_tdm_long"),
    ("TD3+HER", "td3_her"),
    ("TD3+HER planned by value, projected", "ptp_value"),
)


def latent_rows(root: Path = RESULTS) -> list[str]:
    """Each latent-reward learner and planner on the test task, per seed: success and
    (in brackets) the final distance."""
    body = []
    for label, evaluation in LATENT_EVALUATIONS:
        success = Bench(LATENT, evaluation, 100_000).values(root)
        distance = Bench(LATENT, evaluation, 100_000, "final_distance").values(root)
        body.append([label, *(f"{100 * s:.0f}% ({d:.2f})" for s, d in zip(success, distance))])
    header = [
        "latent reward, 100k, 100 episodes (tuning set; planners of commits b04706d to d9e6f71)",
        "seed 0",
        "seed 1",
        "seed 2",
    ]
    return markdown(header, body)


#: MF TDM short at 100k on the training distribution (the true-state threshold)
TRAIN_TASK = (
    ("latent reward, seed 0", "ptp_dyn1_latent_tdm_short_50ep_s0_train_task.json"),
    ("latent reward, seed 1", "ptp_dyn1_latent_tdm_short_50ep_s1_train_task.json"),
    ("true-state reward, seed 0", "ptp_dyn1_state_tdm_short_50ep_s0_train_task.json"),
)


def train_task_rows(root: Path = RESULTS) -> list[str]:
    """How often each TDM alone reaches goals of its training distribution, its final
    distance and its steps to success; untrained TDMs for scale."""
    body = []
    for label, name in TRAIN_TASK:
        (scores,) = seeds_of(checkpoint_scores([root / name]), "mf_tdm_short", 100_000).values()
        body.append(
            [
                label,
                rates([scores["success_rate"]]),
                f"{scores['final_distance']:.2f}",
                f"{scores['mean_steps_to_success']:.0f}",
            ]
        )
    untrained = load(root / "ptp_untrained_tdm_short_s01_train_task.json")
    runs = [untrained[seed] for seed in sorted(untrained)]
    body.append(
        [
            f"untrained, seeds {' / '.join(sorted(untrained))}",
            rates([r["success_rate"] for r in runs]),
            numbers([r["final_distance"] for r in runs]),
            " / ".join(f"{r['mean_steps_to_success']:.0f}" for r in runs),
        ]
    )
    header = ["MF TDM short, 50 episodes", "success", "final distance", "steps to success"]
    return markdown(header, body)


STEP_MODELS = (
    ("latent-reward TDM, seed 0", "latent_s0"),
    ("latent-reward TDM, seed 1", "latent_s1"),
    ("state-reward TDM, seed 0", "state_s0"),
)
STEP_BINS = ("1-5", "6-12", "13-25", "26-50", "51-1000")


def step_count_rows(root: Path = RESULTS) -> list[str]:
    """How each TDM's step counts rank pairs of states by their true steps, and which
    pairs they count within one segment."""
    result = load(root / "latent_step_counts.json")
    body = [
        [
            label,
            f"{result['models'][key]['spearman_vs_true_steps']:.2f}",
            f"{result['models'][key]['value_spearman_vs_true_steps']:.2f}",
            rates([result["models"][key]["false_reach"]]),
            rates([result["models"][key]["recall"]]),
        ]
        for label, key in STEP_MODELS
    ]
    header = [
        "on the Eq. 5 VAE's latents",
        "rank correlation of step counts with true steps",
        "of the value at the largest horizon",
        "pairs beyond 25 true steps counted within 25",
        "pairs within 25 counted within 25",
    ]
    return markdown(header, body)


def distance_by_steps_rows(root: Path = RESULTS) -> list[str]:
    """The median latent L1 distance, and each TDM's value left, by true steps apart."""
    result = load(root / "latent_step_counts.json")
    medians = [("latent L1 distance (Eq. 4's reward)", result["latent_l1"]["median_by_true_steps"])]
    medians += [
        (f"{label}: value left", result["models"][key]["median_value_left_by_true_steps"])
        for label, key in STEP_MODELS
    ]
    body = [[label, *(f"{by[b]:.1f}" for b in STEP_BINS)] for label, by in medians]
    header = ["median, by true steps apart", *STEP_BINS[:-1], "51+"]
    return markdown(header, body)


def flow_ranking_rows(root: Path = RESULTS) -> list[str]:
    """How the latent L1 distance and the L2 distance in a flow's base space rank pairs of
    states by their true steps (``flow_base_ranking.json``)."""
    result = load(root / "flow_base_ranking.json")
    distances = (
        ("latent L1 distance (Eq. 4's reward)", result["latent_l1"]),
        ("L2 distance in the flow's base space", result["flow_base_l2"]),
    )
    body = [
        [
            label,
            f"{report['spearman_vs_true_steps']:.2f}",
            f"{report['spearman_vs_straight_line']:.2f}",
            *(f"{report['median_by_true_steps'][b]:.1f}" for b in STEP_BINS),
        ]
        for label, report in distances
    ]
    header = [
        "distance between the two latents",
        "rank correlation with true steps",
        "with the straight line",
        *(f"median, {b} steps" for b in STEP_BINS[:-1]),
        "median, 51+ steps",
    ]
    return markdown(header, body)


def latent_grid_rows(root: Path = RESULTS) -> list[str]:
    """The runner's ``pointmass_fig2_latent_reward`` grid: mean and seeds."""
    return runner_grid_rows(
        "runs_fig2", "pointmass_fig2_latent_reward", FIG2_CURVES, "11df4b1 to b4e89c1", root
    )


# --- tuning budgets -----------------------------------------------------------------

SCALES_LRS = ("scale1_lr1e-3", "scale10_lr1e-3", "scale1_lr3e-4", "scale10_lr3e-4")
MPC_SETTINGS = ("h15_lr1e-3", "h15_lr3e-4", "h30_lr1e-3", "h30_lr3e-4")


def setting_words(name: str) -> str:
    """A setting's name as words: ``scale10_lr3e-4`` -> ``reward scale 10, lr 3e-4``,
    ``h15_lr1e-3`` -> ``horizon 15, lr 1e-3``."""
    first, lr = name.split("_")
    first = f"reward scale {first[5:]}" if first.startswith("scale") else f"horizon {first[1:]}"
    return f"{first}, lr {lr[2:]}"


def tuning_cells(
    folder: str, experiment: str, methods: Sequence[tuple[str, str, str, Sequence[str]]], steps: int
) -> list[Row]:
    """One row per method and setting (its first the grid's): success and final distance."""
    rows: list[Row] = []
    for method, learner, evaluation, settings in methods:
        for i, setting in enumerate(settings):
            label = f"{learner}_{setting}/{evaluation}"
            cell = Both(
                Grid(folder, experiment, label, steps),
                Grid(folder, experiment, label, steps, "final_distance"),
            )
            shown = setting_words(setting) + (" (the grid's)" if i == 0 else "")
            rows.append((method if i == 0 else "", [Text(shown), cell]))
    return rows


#: (method, learner, evaluation, settings with the grid's first) of each budget
POINTMASS_TUNING = (
    (
        "Planning TDM, validity check (planner of commits caecb32 to 3905c96)",
        "tdm",
        "planning_tdm_valid",
        SCALES_LRS,
    ),
    ("MF TDM short (same models)", "tdm", "mf_tdm_short", SCALES_LRS),
    ("TD3+HER", "td3_her", "td3_her", SCALES_LRS),
    ("TD3+HER planned, validity check", "td3_her", "planning_td3_her_valid", SCALES_LRS),
    ("MF TDM long (max_tau 99)", "tdm_long", "mf_tdm_long", SCALES_LRS),
    ("MPC", "mpc", "mpc", MPC_SETTINGS),
)
SAWYER_SCALES_LRS = ("scale10_lr1e-3", "scale1_lr1e-3", "scale10_lr3e-4", "scale1_lr3e-4")
SAWYER_TUNING = (
    (
        "Planning TDM (planner of commits 253def8 to 81c841a)",
        "tdm",
        "planning_tdm",
        SAWYER_SCALES_LRS,
    ),
    ("MF TDM short (same models)", "tdm", "mf_tdm_short", SAWYER_SCALES_LRS),
    ("TD3+HER", "td3_her", "td3_her", SCALES_LRS),
    (
        "TD3+HER planned (planner of commits 253def8 to 81c841a)",
        "td3_her",
        "planning_td3_her",
        SCALES_LRS,
    ),
    ("MPC", "mpc", "mpc", MPC_SETTINGS),
)


def pointmass_tuning_rows(root: Path = RESULTS) -> list[str]:
    """The pointmass budget: every method's four settings, success (final distance)."""
    rows = tuning_cells("runs_tune_pointmass", "pointmass_fig1_tuning", POINTMASS_TUNING, 40_000)
    header = [
        "method, seed 0, 40k, 20 episodes (tuning set)",
        "setting",
        "success (final distance)",
    ]
    return table_rows(header, rows, SEEDS, root)


def sawyer_tuning_rows(root: Path = RESULTS) -> list[str]:
    """The push-and-reach budget: every method's four settings, success (final distance)."""
    rows = tuning_cells("runs_tune_sawyer", "sawyer_fig1_tuning", SAWYER_TUNING, 100_000)
    header = [
        "method, seed 0, 100k, 50 episodes (tuning set)",
        "setting",
        "success (final distance, m)",
    ]
    return table_rows(header, rows, SEEDS, root)


#: the image budget's methods: (label, experiment of the grid's setting, its curves,
#: experiment of the other settings, learner, their evaluations)
IMAGE_TUNING = (
    (
        "TD3+HER, true-state reward: alone / planned by value, projected",
        "pointmass_fig2",
        ("td3_her", "td3_her/ptp"),
        "pointmass_fig2_tuning",
        "td3_her",
        ("td3_her", "ptp"),
    ),
    (
        "TD3+HER, latent reward: alone / planned by value, projected",
        "pointmass_fig2_latent_reward",
        ("td3_her", "td3_her/ptp"),
        "pointmass_fig2_latent_reward_tuning",
        "td3_her",
        ("td3_her", "ptp"),
    ),
    (
        "TDM, latent reward: MF TDM short / PTP from the prior / graph search, calibrated"
        " / PTP from the graph's path",
        "pointmass_fig2_latent_reward",
        ("mf_tdm_short", "tdm/ptp", "graph_latent_calibrated", "ptp_graph"),
        "pointmass_fig2_latent_reward_tuning",
        "tdm",
        ("mf_tdm_short", "ptp", "graph_latent_calibrated", "ptp_graph"),
    ),
)


def image_tuning_rows(root: Path = RESULTS) -> list[str]:
    """The image budget: each method's evaluations at 50k and 100k in every setting."""
    steps = (50_000, 100_000)
    body = []
    for method, grid, grid_curves, tuning, learner, evaluations in IMAGE_TUNING:
        for i, setting in enumerate(SCALES_LRS):
            if i == 0:
                curves = [("runs_fig2", grid, c) for c in grid_curves]
            else:
                curves = [("runs_fig2", tuning, f"{learner}_{setting}/{e}") for e in evaluations]
            cells = [Several(tuple(Grid(*c, s, seeds=(0,)) for c in curves)) for s in steps]
            shown = setting_words(setting) + (" (the grid's)" if i == 0 else "")
            body.append([method if i == 0 else "", shown, *(c.text(root, SEEDS) for c in cells)])
    header = [
        "method, seed 0, 20 episodes (tuning set; planners of commits 2ba5e9e to cf875b8)",
        "setting",
        "50k",
        "100k",
    ]
    return markdown(header, body)


# --- the runner's Figure 1 grid -------------------------------------------------------

FIG1_CURVES = (
    ("Planning TDM, validity check, K = 4, T = 25", "planning_tdm_valid"),
    ("Planning TDM without it", "planning_tdm"),
    ("MF TDM long (max_tau 99, told the steps left)", "tdm_long/mf_tdm_long"),
    ("MF TDM short", "mf_tdm_short"),
    ("the 25-step TDM told the steps left", "tdm/mf_tdm_long"),
    ("TD3+HER", "td3_her"),
    ("TD3+HER planned, validity check", "planning_td3_her_valid"),
    ("random-shooting MPC", "mpc"),
)


def fig1_rows(root: Path = RESULTS) -> list[str]:
    """Every evaluation of the runner's Figure 1 grid, per seed: success at 20k-40k, final
    distance and steps to success over the oracle's at 40k."""
    columns = (
        (20_000, "success_final"),
        (30_000, "success_final"),
        (40_000, "success_final"),
        (40_000, "final_distance"),
        (40_000, "steps_over_oracle"),
    )
    rows = [(label, [Grid(*FIG1, curve, s, m) for s, m in columns]) for label, curve in FIG1_CURVES]
    header = [
        f"3 seeds, 20 episodes ({FIG1_PLANNER})",
        "20k",
        "30k",
        "40k",
        "final distance at 40k",
        "steps / oracle's at 40k",
    ]
    return table_rows(header, rows, SEEDS, root)


#: the tables this module makes
DOC_TABLES: list[DocTable] = [
    DocTable("readme-pointmass-learning", "README.md", glance_rows),
    DocTable("results-glance-pointmass", "docs/results.md", glance_rows),
    DocTable("results-glance-planners", "docs/results.md", planners_rows),
    DocTable("results-claim1-learning", "docs/results.md", learning_rows),
    DocTable("pointmass_learning_success", "docs/benchmarks.md", learning_rows),
    DocTable("tdm-pointmass-learning", "docs/tdm.md", learning_rows),
    DocTable("results-claim2-mpc", "docs/results.md", mpc_rows),
    DocTable("results-claim2-final-positions", "docs/results.md", final_positions_rows),
    DocTable("results-claim3-state-penalty", "docs/results.md", state_penalty_rows),
    DocTable("results-claim4-grid", "docs/results.md", sawyer_grid_rows),
    DocTable("results-claim4-scripts", "docs/results.md", sawyer_scripts_rows),
    DocTable("results-claim5-planners", "docs/results.md", image_rows),
    DocTable("results-claim5-dynamics-weight", "docs/results.md", dynamics_weight_rows),
    DocTable("results-claim5-grid", "docs/results.md", fig2_rows),
    DocTable("results-claim5-grid-no-dynamics", "docs/results.md", fig2_no_dynamics_rows),
    DocTable("results-claim6-seeds", "docs/results.md", latent_rows),
    DocTable("results-claim6-train-task", "docs/results.md", train_task_rows),
    DocTable("results-claim6-step-counts", "docs/results.md", step_count_rows),
    DocTable("results-claim6-distance-by-steps", "docs/results.md", distance_by_steps_rows),
    DocTable("results-claim6-grid", "docs/results.md", latent_grid_rows),
    DocTable("vae-flow-ranking", "docs/vae.md", flow_ranking_rows),
    DocTable("vae-flow-planning", "docs/vae.md", image_flow_rows),
    DocTable("results-tuning-pointmass", "docs/results.md", pointmass_tuning_rows),
    DocTable("results-tuning-sawyer", "docs/results.md", sawyer_tuning_rows),
    DocTable("results-tuning-image", "docs/results.md", image_tuning_rows),
    DocTable("results-fig1-grid", "docs/results.md", fig1_rows),
]
