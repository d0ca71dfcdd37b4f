"""The planner's evaluation set (docs/planning.md, "How defaults are chosen"): models
trained on Gymnasium-Robotics' PointMaze, then the policy alone and each preset on the
far (start, goal) cell pairs written down in ``benchmarks/protocol/evaluation_set.json``
before any run. Never used to choose a default. ``--set tuning_set`` runs the same on
the tuning set's maze layouts (``benchmarks/protocol/tuning_set.json``), on which
defaults are chosen.

Every step resumes: a model trains in chunks, each saved with its replay buffer under
``--work`` (an interrupted training goes on from its last chunk), and each evaluation
cell (maze, model, seed, preset, task) is one JSON file under ``--out``, skipped once it
exists. ``table`` pools the cells into the docs' table (95% Wilson intervals).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/evaluation_set.py run \\
        --maze PointMaze_Medium-v3 --model tdm_max_tau_25 --seed 0
    .venv/bin/python benchmarks/evaluation_set.py table

Needs the ``pointmaze`` extra (``pip install -e ".[pointmaze]"``).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from doc_tables import DocTable
from pointmaze_planning import register_pointmaze, subgoal_to_observation
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.her import HerReplayBuffer

from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.common.provenance import provenance
from sb3_ptp.planning import SubgoalFollower, SubgoalSpace, replay_buffer_states

#: the sets, each a protocol ``protocol/<set>.json`` with its cells in ``results/<set>/``
SETS = ("evaluation_set", "tuning_set")
PROTOCOLS = Path(__file__).parent / "protocol"
RESULTS = Path(__file__).parent / "results"
PRESETS = ("alone", "cem", "graph", "paper")
#: the preset ``PlanningWrapper(model)`` builds (the second target is on it)
DEFAULT_PRESET = "graph"
#: each heuristic kept in a preset, switched off: ``name -> (preset, what changes)``
ABLATIONS: dict[str, tuple[str, dict[str, Any]]] = {
    "cem_no_failure_memory": ("cem", {"failures": False}),
    "cem_no_seen_check": ("cem", {"keep_near_seen": False}),
    "graph_no_failure_memory": ("graph", {"failures": False}),
    "graph_reach_by_value": ("graph", {"follower": dict(reach_rule="value")}),
    "graph_no_lead": ("graph", {"follower": dict(reach_rule="stopped", lead=False)}),
    "graph_uniform_nodes": ("graph", {"planner": dict(nodes="uniform")}),
    "graph_spread_nodes": ("graph", {"planner": dict(nodes="spread")}),
    "graph_free_waypoints": ("graph", {"planner": dict(waypoint_steps=0.0)}),
}
#: a preset with a part the defaults do not use: ``name -> (preset, what changes)``
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    # CEM's candidates drawn through a flow fit on the seen states, with its check in place
    # of the defaults' seen-state check
    "cem_flow": ("cem", {"density": "fit", "keep_near_seen": False}),
}
EVALUATIONS = PRESETS + tuple(ABLATIONS) + tuple(VARIANTS)
#: training chunk between checkpoints (env steps)
CHUNK = 25_000
#: replay-buffer states kept with a trained model for the planners (graph nodes, bounds,
#: the seen-state check, the tolerances' moves)
SEEN_STATES = 20_000
#: evaluation seeds are offset from training seeds
EVAL_SEED_OFFSET = 10_000


def load_protocol(name: str = "evaluation_set") -> dict[str, Any]:
    return json.loads((PROTOCOLS / f"{name}.json").read_text())


def maze_env(maze: str, settings: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The env id and ``gym.make`` arguments of a maze: a Gymnasium-Robotics maze by its
    id, or a layout of the protocol's own (``env`` with its ``maze_map``)."""
    if "maze_map" in settings:
        return settings["env"], {"maze_map": settings["maze_map"]}
    return maze, {}


class CellTask(gym.Wrapper):
    """PointMaze with ``info["is_success"]`` (from its ``info["success"]``); with
    ``pairs``, episode ``i`` starts in ``pairs[i % len(pairs)][0]``'s cell with the goal in
    the other's (Gymnasium-Robotics' ``reset_cell`` / ``goal_cell`` options)."""

    def __init__(self, env: gym.Env, pairs: list[tuple[list[int], list[int]]] | None = None):
        super().__init__(env)
        self.pairs = pairs
        self.episode = 0

    def reset(self, **kwargs: Any):
        if self.pairs:
            start, goal = self.pairs[self.episode % len(self.pairs)]
            kwargs["options"] = {"reset_cell": np.array(start), "goal_cell": np.array(goal)}
            self.episode += 1
        obs, info = self.env.reset(**kwargs)
        return obs, {**info, "is_success": bool(info.get("success", False))}

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "is_success": bool(info["success"])}


def make_env(maze: str, settings: dict[str, Any], seed: int, pairs=None):
    env_id, env_kwargs = maze_env(maze, settings)
    return make_vec_env(
        env_id,
        n_envs=1,
        seed=seed,
        env_kwargs=env_kwargs,
        wrapper_class=CellTask,
        wrapper_kwargs={"pairs": pairs},
    )


def path_cells(maze_map: np.ndarray, start: tuple[int, int]) -> dict[tuple[int, int], int]:
    """Moves (4-neighbour) from ``start`` to every free cell of ``maze_map`` (breadth first)."""
    steps, frontier = {start: 0}, collections.deque([start])
    while frontier:
        row, col = frontier.popleft()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            cell = (row + dr, col + dc)
            if maze_map[cell] != 1 and cell not in steps:
                steps[cell] = steps[(row, col)] + 1
                frontier.append(cell)
    return steps


def random_far_pairs(maze: str, settings: dict[str, Any]) -> list[tuple[list[int], list[int]]]:
    """One (start, goal) pair of free cells per episode, at least ``min_path_cells`` moves
    apart by path, drawn with the protocol's seed (the maze's ``random_far_pairs``)."""
    env_id, env_kwargs = maze_env(maze, settings)
    env = gym.make(env_id, **env_kwargs)
    drawn = settings["random_far_pairs"]
    maze_map = np.array(env.unwrapped.maze.maze_map)
    env.close()
    free = [tuple(int(i) for i in cell) for cell in np.argwhere(maze_map != 1)]
    far = [
        (list(start), list(goal))
        for start in free
        for goal, moves in path_cells(maze_map, start).items()
        if moves >= drawn["min_path_cells"]
    ]
    rng = np.random.default_rng(drawn["seed"])
    return [far[i] for i in rng.choice(len(far), drawn["episodes"], replace=True)]


def tasks(maze: str, settings: dict[str, Any]) -> dict[str, tuple[list, int]]:
    """Each task of the maze: its (start, goal) pairs and its episodes."""
    named = {
        f"pair{i}": ([(pair["start"], pair["goal"])], settings["episodes_per_far_pair"])
        for i, pair in enumerate(settings["far_pairs"])
    }
    named["random"] = (random_far_pairs(maze, settings), settings["random_far_pairs"]["episodes"])
    return named


def new_model(name: str, env, seed: int, episode_steps: int) -> BaseAlgorithm:
    """A model of the protocol at its library's defaults (HER: the env's sparse reward),
    but for HER's ``learning_starts``: SB3's ``HerReplayBuffer`` cannot sample before an
    episode has ended, so its learners start learning after the first episode (SB3's own
    advice when its default of 100 steps is shorter)."""
    if name.startswith("tdm_max_tau_"):
        max_tau = int(name.rsplit("_", 1)[1])
        return TDM("MultiInputPolicy", env, max_tau=max_tau, seed=seed)
    algorithms = {"sac_her_sparse": SAC, "td3_her_sparse": TD3}
    return algorithms[name](
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        learning_starts=episode_steps + 1,
        seed=seed,
    )


def model_class(name: str) -> type[BaseAlgorithm]:
    return TDM if name.startswith("tdm") else {"sac_her_sparse": SAC, "td3_her_sparse": TD3}[name]


def train(maze: str, name: str, seed: int, settings: dict[str, Any], work: Path) -> Path:
    """Train (or go on training) model ``name`` to the maze's env steps in chunks of
    :data:`CHUNK`, each checkpointed with its replay buffer; then keep the final model
    and :data:`SEEN_STATES` of its buffer's states. Returns the run's folder."""
    folder = work / maze / name / f"seed{seed}"
    final, seen_file = folder / "final.zip", folder / "seen.npz"
    if final.exists() and seen_file.exists():
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    steps = settings["train_env_steps"]
    env = make_env(maze, settings, seed)
    checkpoint, buffer = folder / "checkpoint.zip", folder / "buffer.pkl"
    if checkpoint.exists() and buffer.exists():
        model = model_class(name).load(checkpoint, env=env)
        model.load_replay_buffer(buffer)
    else:
        model = new_model(name, env, seed, settings["episode_steps"])
    started = time.perf_counter()
    while model.num_timesteps < steps:
        chunk = min(CHUNK, steps - model.num_timesteps)
        model.learn(chunk, reset_num_timesteps=False)
        model.save(checkpoint)
        model.save_replay_buffer(buffer)
        print(f"{maze} {name} seed {seed}: {model.num_timesteps} env steps", flush=True)
    seen = replay_buffer_states(model)
    rows = np.random.default_rng(seed).choice(len(seen["achieved_goal"]), SEEN_STATES, False)
    np.savez_compressed(seen_file, **{key: value[rows] for key, value in seen.items()})
    model.save(final, exclude=["replay_buffer"])
    (folder / "training.json").write_text(
        json.dumps(
            {"env_steps": model.num_timesteps, "chunk_s": time.perf_counter() - started}, indent=2
        )
    )
    return folder


def planned(
    model: BaseAlgorithm, evaluation: str, seen: dict, settings: dict[str, Any], seed: int
) -> PlanningWrapper:
    """A preset at its defaults, one with a heuristic switched off (:data:`ABLATIONS`) or
    with another part (:data:`VARIANTS`), told only how a sub-goal becomes an observation
    (which the env does not say)."""
    preset, changes = {**ABLATIONS, **VARIANTS}.get(evaluation, (evaluation, {}))
    follower = changes.get("follower")
    return PlanningWrapper(
        model,
        planner={"name": preset, **changes.get("planner", {})},
        space=SubgoalSpace(
            to_observation=subgoal_to_observation,
            seen_states=seen,
            keep_near_seen=changes.get("keep_near_seen"),
            density=changes.get("density"),
        ),
        follower=None if follower is None else SubgoalFollower(**follower),
        failures=changes.get("failures", True),
        episode_steps=settings["episode_steps"],
        seed=seed,
    )


def evaluate_cell(
    maze: str,
    name: str,
    seed: int,
    preset: str,
    task: str,
    pairs: list,
    episodes: int,
    folder: Path,
    out: Path,
    settings: dict[str, Any],
    max_episodes: int | None = None,
) -> dict[str, Any]:
    """One cell: the policy alone or a preset at its defaults (told only how a sub-goal
    becomes an observation, which the env does not say) on one task (its ``pairs`` and
    ``episodes``, :func:`tasks`), on its first ``max_episodes`` episodes where given (the
    table shows each cell's count)."""
    path = out / maze / name / f"seed{seed}" / f"{preset}_{task}.json"
    if path.exists():
        return json.loads(path.read_text())
    episodes = min(episodes, max_episodes or episodes)
    env = make_env(maze, settings, EVAL_SEED_OFFSET + seed, pairs)
    # with the env: SB3 builds a HER model's (empty) replay buffer from it at load
    model = model_class(name).load(folder / "final.zip", env=env, device="cpu")
    started = time.perf_counter()
    if preset == "alone":
        policy = model
        extra = dict(tau_mode="fixed", tau=model.max_tau) if isinstance(model, TDM) else {}
    else:
        policy = planned(model, preset, dict(np.load(folder / "seen.npz")), settings, seed)
        extra = {}
    scores = evaluate_goal_policy(policy, env, episodes, seed=EVAL_SEED_OFFSET + seed, **extra)
    row = {
        "maze": maze,
        "model": name,
        "seed": seed,
        "preset": preset,
        "task": task,
        "episodes": episodes,
        "successes": int(round(scores["success_rate"] * episodes)),
        "success_rate": scores["success_rate"],
        "mean_steps_to_success": scores.get("mean_steps_to_success"),
        "eval_wall_s": round(time.perf_counter() - started, 1),
        "provenance": provenance(),
    }
    if preset != "alone":
        stats = policy.stats
        row["planner"] = type(policy.planner).__name__
        row["plan_ms"] = stats.ms_per_plan
        row["direct_plan_share"] = stats.direct_share
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(row, indent=2))
    print(json.dumps({k: v for k, v in row.items() if k != "provenance"}), flush=True)
    return row


@contextlib.contextmanager
def claimed(folder: Path):
    """Hold ``folder`` for this process (yields False where a live process holds it), so
    that several ``run`` processes can share one grid: each trains and evaluates the
    (maze, model, seed) runs no other one holds. A holder that died leaves a stale claim,
    which the next process takes over."""
    folder.mkdir(parents=True, exist_ok=True)
    claim = folder / "claim.pid"
    try:
        descriptor = os.open(claim, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        holder = int(claim.read_text() or 0)
        try:
            os.kill(holder, 0)
            alive = holder != os.getpid()
        except (OSError, ValueError):
            alive = False
        if alive:
            yield False
            return
        claim.write_text(str(os.getpid()))
    else:
        os.write(descriptor, str(os.getpid()).encode())
        os.close(descriptor)
    try:
        yield True
    finally:
        claim.unlink(missing_ok=True)


def run(args: argparse.Namespace) -> None:
    register_pointmaze()
    protocol = load_protocol(args.set)
    work, out = Path(args.work or f"outputs/{args.set}"), Path(args.out or RESULTS / args.set)
    th.set_num_threads(args.threads)
    for maze in args.maze or list(protocol["mazes"]):
        settings = protocol["mazes"][maze]
        maze_tasks = tasks(maze, settings)
        for name in args.model or settings["models"]:
            for seed in args.seed if args.seed is not None else protocol["seeds"]:
                with claimed(work / maze / name / f"seed{seed}") as ours:
                    if not ours:
                        print(f"{maze} {name} seed {seed}: another process holds it", flush=True)
                        continue
                    folder = train(maze, name, seed, settings, work)
                    for task, (pairs, episodes) in maze_tasks.items():
                        for preset in args.preset or PRESETS:
                            evaluate_cell(
                                maze,
                                name,
                                seed,
                                preset,
                                task,
                                pairs,
                                episodes,
                                folder,
                                out,
                                settings,
                                args.max_episodes,
                            )


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95% Wilson score interval of a success rate."""
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


Counts = dict[tuple[str, str, str, str], dict[int, list[int]]]
TaskCounts = dict[tuple[str, str, str, str], dict[tuple[int, str], list[int]]]


def task_counts(out: Path) -> TaskCounts:
    """Successes and episodes per (maze, model, preset, "far" or "random") and (seed,
    task)."""
    cells: TaskCounts = collections.defaultdict(dict)
    for path in sorted(out.glob("*/*/seed*/*.json")):
        row = json.loads(path.read_text())
        group = "random" if row["task"] == "random" else "far"
        key = (row["maze"], row["model"], row["preset"], group)
        cells[key][(row["seed"], row["task"])] = [row["successes"], row["episodes"]]
    return cells


def counts(out: Path) -> Counts:
    """Successes and episodes per (maze, model, preset, "far" or "random") and seed."""
    cells: Counts = collections.defaultdict(dict)
    for key, tasks_of in task_counts(out).items():
        for (seed, _), (successes, episodes) in tasks_of.items():
            total = cells[key].setdefault(seed, [0, 0])
            total[0] += successes
            total[1] += episodes
    return cells


def pooled(seeds: dict[int, list[int]], interval: bool = True) -> str:
    """The seeds' episodes pooled: the rate, its 95% Wilson interval and the episodes."""
    successes = sum(seed[0] for seed in seeds.values())
    n = sum(seed[1] for seed in seeds.values())
    if not n:
        return "-"
    if not interval:
        return f"{100 * successes / n:.0f}%"
    low, high = wilson(successes, n)
    return f"{100 * successes / n:.0f}% [{100 * low:.0f}, {100 * high:.0f}] ({n} ep.)"


def table_rows(out: Path) -> list[str]:
    """The docs' table: per maze, model and preset, the far pairs and the random far
    pairs, each seed's success and the seeds' episodes pooled with a 95% Wilson
    interval ("-" where a seed is not measured yet)."""
    cells = counts(out)
    lines = [
        "| maze | model | preset | far pairs, seeds 0 / 1 / 2 | pooled [95%] "
        "| random far pairs, seeds 0 / 1 / 2 | pooled [95%] |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    keys = sorted({key[:3] for key in cells}, key=lambda k: (k[0], k[1], EVALUATIONS.index(k[2])))
    for maze, name, preset in keys:
        parts = []
        for group in ("far", "random"):
            seeds = cells.get((maze, name, preset, group), {})
            per_seed = " / ".join(
                f"{100 * seeds[seed][0] / seeds[seed][1]:.0f}" if seed in seeds else "-"
                for seed in (0, 1, 2)
            )
            parts += [f"{per_seed}%" if seeds else "-", pooled(seeds)]
        lines.append(
            f"| {maze.removesuffix('-v3')} | {name} | {preset} | " + " | ".join(parts) + " |"
        )
    return lines


def against_alone(preset: list[int], alone: list[int]) -> str:
    """A preset's pooled success against the policy alone's: "above" or "below" where the
    95% intervals do not overlap, else "tie"."""
    (low, high), (alone_low, alone_high) = wilson(*preset), wilson(*alone)
    if low > alone_high:
        return "above"
    return "below" if high < alone_low else "tie"


def target_rows(out: Path) -> list[str]:
    """The protocol's targets, per maze, model, preset and task group, on the (seed, task)
    cells both the preset and the policy alone have: every preset at or above the policy
    alone (overlapping intervals are a tie); the default preset 30 points above it
    wherever it is below 70%; the default around TDM on the Medium far pairs at least
    90%."""
    cells = task_counts(out)
    lines = [
        "| maze | model | preset | pairs | seeds | alone | preset | against alone "
        "| +30 points where alone < 70% | >= 90% (TDM, Medium far pairs) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for maze, name, preset, group in sorted(
        cells, key=lambda k: (k[0], k[1], EVALUATIONS.index(k[2]), k[3])
    ):
        alone_cells = cells.get((maze, name, "alone", group), {})
        shared = sorted(set(cells[(maze, name, preset, group)]) & set(alone_cells))
        if preset == "alone" or not shared:
            continue
        mine = [sum(cells[(maze, name, preset, group)][k][i] for k in shared) for i in (0, 1)]
        alone = [sum(alone_cells[k][i] for k in shared) for i in (0, 1)]
        seeds = sorted({seed for seed, _ in shared})
        rate, alone_rate = 100 * mine[0] / mine[1], 100 * alone[0] / alone[1]
        lift = "-"
        if preset == DEFAULT_PRESET and alone_rate < 70:
            lift = "met" if rate >= alone_rate + 30 else "missed"
        floor = "-"
        medium_far = maze.startswith("PointMaze_Medium") and group == "far"
        if preset == DEFAULT_PRESET and name.startswith("tdm") and medium_far:
            floor = "met" if rate >= 90 else "missed"
        lines.append(
            f"| {maze.removesuffix('-v3')} | {name} | {preset} | {group} "
            f"| {' '.join(map(str, seeds))} | {alone_rate:.0f}% | {rate:.0f}% "
            f"| {against_alone(mine, alone)} | {lift} | {floor} |"
        )
    return lines


def summary_rows(out: Path) -> list[str]:
    """The README's table: per maze and model, the policy alone and each preset on the far
    pairs and on the random far pairs, seeds pooled, with how many seeds each has."""
    cells = counts(out)
    lines = [
        "| maze | model | " + " | ".join(PRESETS) + " |",
        "| --- | --- | " + " | ".join("---" for _ in PRESETS) + " |",
    ]
    for maze, name in sorted({key[:2] for key in cells}):
        results = []
        for preset in PRESETS:
            far, random = (
                cells.get((maze, name, preset, group), {}) for group in ("far", "random")
            )
            seeds = len(set(far) | set(random))
            results.append(
                f"{pooled(far, False)} / {pooled(random, False)} ({seeds})" if seeds else "-"
            )
        lines.append(f"| {maze.removesuffix('-v3')} | {name} | " + " | ".join(results) + " |")
    return lines


#: each set's table in docs/planning.md (:mod:`doc_tables`), named as the set
DOC_TABLES = [
    DocTable(name, "docs/planning.md", lambda name=name: table_rows(RESULTS / name))
    for name in SETS
] + [
    DocTable("readme-evaluation-set", "README.md", lambda: summary_rows(RESULTS / SETS[0])),
    DocTable("evaluation_set_targets", "docs/planning.md", lambda: target_rows(RESULTS / SETS[0])),
]


def table(args: argparse.Namespace) -> None:
    print("\n".join(table_rows(Path(args.out or RESULTS / args.set))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run_parser = commands.add_parser("run", help="train and evaluate what is not done yet")
    run_parser.add_argument("--maze", action="append", help="default: every maze")
    run_parser.add_argument("--model", action="append", help="default: the maze's models")
    run_parser.add_argument("--seed", type=int, action="append", help="default: 0 1 2")
    run_parser.add_argument(
        "--preset", action="append", choices=EVALUATIONS, help="default: the presets"
    )
    run_parser.add_argument(
        "--max-episodes", type=int, help="at most this many episodes per task (a slow preset)"
    )
    run_parser.add_argument("--threads", type=int, default=1)
    run_parser.add_argument("--work", help="models (default: outputs/<set>)")
    run_parser.add_argument("--out", help="cells (default: benchmarks/results/<set>)")
    table_parser = commands.add_parser(
        "table", help="print the table (benchmarks/doc_tables.py puts it in the docs)"
    )
    table_parser.add_argument("--out", help="cells (default: benchmarks/results/<set>)")
    for command in (run_parser, table_parser):
        command.add_argument(
            "--set",
            choices=SETS,
            default="evaluation_set",
            help="the protocol (default: %(default)s)",
        )
    args = parser.parse_args()
    run(args) if args.command == "run" else table(args)


if __name__ == "__main__":
    main()
