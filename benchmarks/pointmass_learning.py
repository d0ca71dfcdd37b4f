"""Success on the pointmass long-horizon test task against env steps (paper Section 5.1).

Each learner (``LEARNERS``) is trained once per seed on ``ptp/PointmassUWall-v0``; at
every checkpoint each of its evaluations (``EVALUATIONS``) runs on
``ptp/PointmassUWall-Test-v0``. The TDM with ``max_tau=25`` serves both MF TDM (short
horizon) and Planning TDM, TD3+HER serves both TD3+HER and TD3+HER with the planner, so
every method at a checkpoint has had exactly the same experience. Steps to success are
compared with the shortest-path oracle's on the same start and goal. The JSON is
rewritten after every checkpoint and every evaluation, so a cut-off run keeps what it
measured; ``--save-dir`` keeps the model of every checkpoint too, saved before its
evaluations (``--resume`` then goes on from the last one, running the evaluations it
lacks; to evaluate other planner settings on the same trained models,
``benchmarks/evaluate_checkpoints.py``).

    .venv/bin/python benchmarks/pointmass_learning.py --steps 20000 40000 --seeds 0 1 2 \
        --evaluations mf_tdm_short planning_tdm_valid mf_tdm_long td3_her \
        --final-evaluations planning_tdm planning_td3_her_valid --final-episodes 50
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

import gym_ptp  # noqa: F401  (registers the ids)
from gym_ptp import geometry
from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.common.baselines import make_sac_her, make_td3_her
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.common.provenance import provenance
from sb3_ptp.experiments.metrics import pointmass_oracle_steps, steps_over_oracle
from sb3_ptp.planning import (
    Follower,
    PaperCEM,
    ScheduleFollower,
    SubgoalSpace,
    TDMValue,
    ValueAdapter,
)
from sb3_ptp.planning.values import UNCALIBRATED_TOLERANCES
from sb3_ptp.vae.wrapper import load_buffer_states, save_buffer_states

TRAIN_ID = "ptp/PointmassUWall-v0"
TEST_ID = "ptp/PointmassUWall-Test-v0"
EPISODE_STEPS = 100
SHORT_TAU = 25

Evaluation = Callable[[BaseAlgorithm, VecEnv, int, int], dict[str, Any]]


@dataclass
class Learner:
    """How to build a learner (``build(env, seed)``) and the evaluations run on it."""

    build: Callable[[VecEnv, int], BaseAlgorithm]
    evaluations: tuple[str, ...]


def _planned(
    model: BaseAlgorithm,
    env: VecEnv,
    n: int,
    seed: int,
    space: SubgoalSpace | None = None,
    follower: Follower | None = None,
    value: ValueAdapter | None = None,
) -> dict:
    """Planning TDM's settings (SPEC.md): K = 4 segments of T = 25 steps (Eq. 3, the
    paper's schedule unless ``follower`` says otherwise)."""
    planner = PlanningWrapper(
        model,
        planner=PaperCEM(n_segments=4, segment_steps=SHORT_TAU),
        space=space,
        follower=follower,
        value=value,
        seed=seed,
    )
    return evaluate_goal_policy(planner, env, n, seed=seed)


def _valid() -> SubgoalSpace:
    """The sub-goal space with the state-validity check ("state penalty")."""
    return SubgoalSpace(is_valid=geometry.is_valid_state)


def _pointmass_tolerances(model: TDM) -> TDMValue:
    """The TDM's value with the tolerances of ``adaptive_horizon``'s measurements: 0.2 of
    value a shorter horizon may lose (a 0.25 step of the pointmass is worth 0.25), and a
    reach of 1.0 (unused by the schedule)."""
    tolerance, reach = UNCALIBRATED_TOLERANCES
    return TDMValue(model, tolerance=tolerance, reach=reach)


EVALUATIONS: dict[str, Evaluation] = {
    # MF TDM, long horizon: told the steps left in the episode.
    "mf_tdm_long": lambda model, env, n, seed: evaluate_goal_policy(
        model, env, n, tau_mode="remaining", seed=seed
    ),
    # MF TDM, short horizon: tau counting 25..0 and restarting, as during training.
    "mf_tdm_short": lambda model, env, n, seed: evaluate_goal_policy(
        model, env, n, tau_mode="fixed", tau=SHORT_TAU, seed=seed
    ),
    # Planning TDM (Eq. 3), without and with the state-validity check ("state penalty").
    "planning_tdm": lambda model, env, n, seed: _planned(model, env, n, seed),
    "planning_tdm_valid": lambda model, env, n, seed: _planned(model, env, n, seed, _valid()),
    # The same with the policy told the steps it needs (segments end at their sub-goal).
    "planning_tdm_valid_adaptive": lambda model, env, n, seed: _planned(
        model,
        env,
        n,
        seed,
        _valid(),
        ScheduleFollower(segment_steps=SHORT_TAU, adaptive_horizon=True),
        _pointmass_tolerances(model),
    ),
    # The paper's model-free baseline, SB3's TD3 + HER, alone and with the planner.
    "td3_her": lambda model, env, n, seed: evaluate_goal_policy(model, env, n, seed=seed),
    "planning_td3_her_valid": lambda model, env, n, seed: _planned(model, env, n, seed, _valid()),
}

LEARNERS: dict[str, Learner] = {
    "tdm_short": Learner(
        lambda env, seed: TDM("MultiInputPolicy", env, max_tau=SHORT_TAU, seed=seed),
        ("mf_tdm_short", "planning_tdm_valid", "planning_tdm", "planning_tdm_valid_adaptive"),
    ),
    # The same TDM with two gradient steps per env step (SPEC.md: one): does more critic
    # training per env step close the steps-to-success gap at 40k?
    "tdm_short_utd2": Learner(
        lambda env, seed: TDM(
            "MultiInputPolicy", env, max_tau=SHORT_TAU, gradient_steps=2, seed=seed
        ),
        ("mf_tdm_short", "planning_tdm_valid", "planning_tdm_valid_adaptive"),
    ),
    "td3_her_utd2": Learner(
        lambda env, seed: make_td3_her(env, seed=seed, gradient_steps=2), ("td3_her",)
    ),
    "tdm_long": Learner(
        lambda env, seed: TDM("MultiInputPolicy", env, max_tau=EPISODE_STEPS - 1, seed=seed),
        ("mf_tdm_long",),
    ),
    "td3_her": Learner(
        lambda env, seed: make_td3_her(env, seed=seed), ("td3_her", "planning_td3_her_valid")
    ),
    "sac_her": Learner(lambda env, seed: make_sac_her(env, seed=seed), ("td3_her",)),
}


def steps_ratio(scores: dict[str, Any]) -> float | None:
    """Mean over successful episodes of steps to success / the oracle's steps."""
    return steps_over_oracle(scores, pointmass_oracle_steps)


@dataclass
class Suite:
    """A task to learn: train and test ids, learners, evaluations and how to compare
    steps to success with an optimum (None where no oracle exists)."""

    train_id: str
    test_id: str
    learners: dict[str, Learner]
    evaluations: dict[str, Evaluation]
    steps_ratio: Callable[[dict[str, Any]], float | None] | None = None
    #: applied to the training and the test VecEnv (e.g. a latent goal wrapper)
    wrap: Callable[[VecEnv], VecEnv] | None = None


POINTMASS = Suite(TRAIN_ID, TEST_ID, LEARNERS, EVALUATIONS, steps_ratio)


def evaluate(
    suite: Suite, name: str, model: BaseAlgorithm, eval_env: VecEnv, episodes: int, seed: int
) -> dict[str, Any]:
    """Scores of evaluation ``name`` of a model trained with ``seed`` (lists left out)."""
    start = time.perf_counter()
    scores = suite.evaluations[name](model, eval_env, episodes, 10_000 + seed)
    ratio = suite.steps_ratio(scores) if suite.steps_ratio else None
    return {
        "eval_wall_s": round(time.perf_counter() - start, 1),
        "steps_to_success_over_oracle": ratio,
        **{key: value for key, value in scores.items() if not isinstance(value, list)},
    }


def make_envs(suite: Suite, seed: int, env_kwargs: dict, n_envs: int = 1) -> tuple[VecEnv, VecEnv]:
    """Training VecEnv (``n_envs`` envs) and test VecEnv (one env) of one seed."""
    env = make_vec_env(suite.train_id, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs)
    eval_env = make_vec_env(suite.test_id, n_envs=1, seed=10_000 + seed, env_kwargs=env_kwargs)
    if suite.wrap is not None:
        env, eval_env = suite.wrap(env), suite.wrap(eval_env)
    return env, eval_env


def saved_runs(
    paths: list[str], learner: str, seeds: list[int] | None
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The runs of ``learner`` (of ``seeds``, default all) in learning-benchmark JSON files,
    and the settings they were trained with.

    :raises ValueError: if there is no such run, or the files' env settings differ
    """
    files = [json.loads(Path(path).read_text()) for path in paths]
    records = [
        run
        for data in files
        for run in data["runs"]
        if run and run["learner"] == learner and (not seeds or run["seed"] in seeds)
    ]
    if not records:
        raise ValueError(f"no run of {learner!r} in {paths}")
    env_kwargs = {json.dumps(data["settings"]["env_kwargs"], sort_keys=True) for data in files}
    if len(env_kwargs) != 1:
        raise ValueError(f"the runs were trained with different env settings: {env_kwargs}")
    return records, files[0]["settings"]


def buffer_path(save_dir: str, learner: str, seed: int, steps: int) -> Path:
    """Where the replay buffer of a run's checkpoint is kept (only the latest one is)."""
    return Path(save_dir) / f"{learner}_seed{seed}_{steps}_buffer.pkl"


def buffer_states_path(buffer: Path) -> Path:
    """Where the true states of a saved buffer's latents are kept (image runs with the
    true-state reward: ``save_buffer_states``)."""
    return buffer.with_name(buffer.stem + "_states.npz")


def load_saved_buffer(model: BaseAlgorithm, env: VecEnv, buffer: Path) -> None:
    """Load a checkpoint's replay buffer into ``model`` and, where they were saved, the
    true states of its latents into ``env`` (image runs with the true-state reward; an
    evaluation goes on without them)."""
    model.load_replay_buffer(buffer)
    if buffer_states_path(buffer).exists():
        load_buffer_states(env, buffer_states_path(buffer))


def resume(
    model: BaseAlgorithm, previous: dict[str, Any] | None, save_dir: str | None
) -> tuple[BaseAlgorithm, float] | None:
    """A model of ``model``'s class loaded from an earlier run's last checkpoint, with its
    replay buffer and training seconds, when both were saved; else None."""
    if not previous or not previous["checkpoints"] or not save_dir:
        return None
    last = previous["checkpoints"][-1]
    buffer = buffer_path(save_dir, previous["learner"], previous["seed"], last["env_steps"])
    if "model" not in last or not Path(last["model"]).exists() or not buffer.exists():
        return None
    loaded = type(model).load(last["model"], env=model.get_env())
    loaded.load_replay_buffer(buffer)
    load_buffer_states(loaded.get_env(), buffer_states_path(buffer))
    return loaded, float(last["train_wall_s"])


def check_unrecorded_checkpoints(
    save_dir: str | None, learner: str, seed: int, previous: dict[str, Any] | None
) -> None:
    """Refuse to train ``learner`` with ``seed`` into ``save_dir`` when the folder holds
    checkpoints of that run which ``previous`` (its record in ``--out``) does not name:
    training again would overwrite them, and every result measured on them would then
    describe a model that no longer exists.

    :raises ValueError: naming the first such checkpoint and what to do instead
    """
    if not save_dir:
        return
    checkpoints = previous["checkpoints"] if previous else []
    named = {Path(c["model"]).resolve() for c in checkpoints if "model" in c}
    unrecorded = sorted(
        path
        for path in Path(save_dir).glob(f"{learner}_seed{seed}_*.zip")
        if path.resolve() not in named
    )
    if unrecorded:
        raise ValueError(
            f"{unrecorded[0]} exists, but --out has no record of it: training {learner} "
            f"seed {seed} again would overwrite it. Pass the JSON that made it as --out "
            "(with --resume) to go on, --reevaluate it, or choose another --save-dir"
        )


def mismatched_settings(
    recorded: dict[str, Any], settings: dict[str, Any], checked: tuple[str, ...], source: str
) -> str | None:
    """Why runs recorded with ``recorded`` (the settings of ``source``) must not be
    resumed or evaluated under ``settings``: the first of ``checked`` that both record
    with different values (e.g. another VAE); None when they agree."""
    for key in checked:
        if key in recorded and key in settings and recorded[key] != settings[key]:
            return f"{source} was made with {key}={recorded[key]!r}, not {settings[key]!r}"
    return None


def due_evaluations(spec: Learner, args: argparse.Namespace, final: bool) -> list[tuple[str, int]]:
    """The evaluations a checkpoint gets, with their episodes: ``--evaluations`` at every
    checkpoint, ``--final-evaluations`` at the last one only."""
    due = []
    for name in spec.evaluations:
        if name in args.evaluations:
            due.append((name, args.episodes))
        elif final and name in args.final_evaluations:
            due.append((name, args.final_episodes))
    return due


def run(
    suite: Suite,
    learner: str,
    seed: int,
    args: argparse.Namespace,
    previous: dict[str, Any] | None = None,
) -> Iterator[dict]:
    """Train ``learner`` with ``seed``, save each checkpoint, then run its evaluations one
    by one, yielding the record after the save and after every evaluation (the caller
    writes the JSON each time, so an interruption loses at most the evaluation under
    way). With ``previous`` (this run's record in an earlier JSON) and its saved model
    and buffer, go on from its last checkpoint instead of starting over, first running
    the evaluations it still lacks."""
    spec = suite.learners[learner]
    env, eval_env = make_envs(suite, seed, args.env_kwargs, args.n_envs)
    model, train_seconds = spec.build(env, seed), 0.0
    resumed = resume(model, previous, args.save_dir)
    if resumed is None:
        previous = None
    else:
        model, train_seconds = resumed
    record: dict[str, Any] = previous or {"learner": learner, "seed": seed, "checkpoints": []}
    if previous:  # the interrupted checkpoint's missing evaluations
        point = record["checkpoints"][-1]
        yield from evaluate_checkpoint(suite, spec, args, model, eval_env, seed, record, point)
    for steps in sorted(args.steps):
        if steps <= model.num_timesteps:
            continue  # measured before the interruption
        start = time.perf_counter()
        model.learn(steps - model.num_timesteps, reset_num_timesteps=False)
        train_seconds += time.perf_counter() - start
        point: dict[str, Any] = {
            "env_steps": model.num_timesteps,
            "train_wall_s": round(train_seconds, 1),
        }
        if args.save_dir:
            path = Path(args.save_dir) / f"{learner}_seed{seed}_{model.num_timesteps}.zip"
            model.save(path)
            buffer = buffer_path(args.save_dir, learner, seed, model.num_timesteps)
            model.save_replay_buffer(buffer)
            save_buffer_states(env, model.replay_buffer, buffer_states_path(buffer))
            point["model"] = str(path)
        record["checkpoints"].append(point)
        yield record  # the caller writes the JSON before asking for more
        if args.save_dir:  # now the JSON names this checkpoint: older buffers can go
            kept = buffer_path(args.save_dir, learner, seed, model.num_timesteps)
            for old in Path(args.save_dir).glob(f"{learner}_seed{seed}_*_buffer*"):
                if old not in (kept, buffer_states_path(kept)):
                    old.unlink()
        yield from evaluate_checkpoint(suite, spec, args, model, eval_env, seed, record, point)


def evaluate_checkpoint(
    suite: Suite,
    spec: Learner,
    args: argparse.Namespace,
    model: BaseAlgorithm,
    eval_env: VecEnv,
    seed: int,
    record: dict[str, Any],
    point: dict[str, Any],
) -> Iterator[dict]:
    """Run the evaluations ``point`` (a checkpoint of ``record``) is due and lacks,
    yielding ``record`` after each one."""
    final = point["env_steps"] >= max(args.steps)
    for name, episodes in due_evaluations(spec, args, final):
        if name in point:
            continue  # measured before an interruption
        point[name] = evaluate(suite, name, model, eval_env, episodes, seed)
        yield record
    summary = {key: value for key, value in point.items() if key != "model"}
    print(json.dumps({"learner": record["learner"], "seed": seed, **summary}), flush=True)


def main(
    suite: Suite = POINTMASS,
    default_out: str = "pointmass_learning.json",
    argv: list[str] | None = None,
    description: str | None = None,
    settings: dict[str, Any] | None = None,
    checked: tuple[str, ...] = (),
) -> None:
    """Parse ``argv`` (default: the command line) and run the benchmark on ``suite``;
    ``settings`` go into the JSON's settings too, and ``--resume`` refuses a JSON that
    recorded other values of the ``checked`` ones."""
    parser = argparse.ArgumentParser(description=description or __doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, nargs="+", default=[20_000, 40_000])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    learners, evaluations = list(suite.learners), list(suite.evaluations)
    parser.add_argument("--learners", nargs="+", default=learners, choices=learners)
    parser.add_argument("--evaluations", nargs="+", default=evaluations, choices=evaluations)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument(
        "--final-evaluations",
        nargs="*",
        default=[],
        choices=evaluations,
        help="evaluations run only at the last checkpoint",
    )
    parser.add_argument("--final-episodes", type=int, default=50)
    parser.add_argument("--reward-type", default="dense", choices=["dense", "sparse"])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--out", default=f"benchmarks/results/{default_out}")
    parser.add_argument(
        "--save-dir",
        help="save each learner's model at every checkpoint (and its latest replay buffer)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="go on from the last checkpoint of each run in --out whose model and buffer "
        "are in --save-dir (a new episode starts there; random streams are not restored)",
    )
    parser.add_argument(
        "--n-envs",
        type=int,
        default=1,
        help="envs of the training VecEnv (learners update once per env step whatever it is)",
    )
    args = parser.parse_args(argv)
    args.env_kwargs = {"reward_type": args.reward_type}
    th.set_num_threads(args.threads)
    out = Path(args.out)
    settings = {**vars(args), **(settings or {})}
    earlier_file = json.loads(out.read_text()) if args.resume and out.exists() else None
    earlier = earlier_file["runs"] if earlier_file else []
    if earlier_file and (
        why := mismatched_settings(earlier_file["settings"], settings, checked, str(out))
    ):
        parser.error(why)
    chosen = {(learner, seed) for seed in args.seeds for learner in args.learners}
    # the earlier runs this invocation does not redo are kept as they are
    kept = [r for r in earlier if r and (r["learner"], r["seed"]) not in chosen]
    results: dict[str, Any] = {"settings": settings, "runs": kept, "provenance": provenance()}
    out.parent.mkdir(parents=True, exist_ok=True)
    previous_runs = {
        (learner, seed): next(
            (r for r in earlier if r and r["learner"] == learner and r["seed"] == seed), None
        )
        for seed in args.seeds
        for learner in args.learners
    }
    for (learner, seed), previous in previous_runs.items():  # before any run starts
        check_unrecorded_checkpoints(args.save_dir, learner, seed, previous)
    for (learner, seed), previous in previous_runs.items():
        results["runs"].append(previous)
        for record in run(suite, learner, seed, args, previous):
            results["runs"][-1] = record
            out.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
