"""The main job on a small default (README's first command): Planning TDM on the pointmass.

1. Train a TDM (``max_tau=25``) on the pointmass training distribution
   (``ptp/PointmassUWall-v0``), with a progress bar and TensorBoard logs.
2. Evaluate it on the long-horizon test task (``ptp/PointmassUWall-Test-v0``) without
   planning (model-free TDM, tau counting 25..0), with the paper's schedule (K=4
   segments of T=25 steps, Eq. 3), with CEM sub-goal planning at the defaults
   (sub-goal counts and segments from the TDM's own step counts, sub-goals near the
   states in its replay buffer and checked for validity) and with graph search over the
   replay buffer (``planner="graph"``).
3. Save a picture of a planned episode (the first success of up to five) with its
   sub-goals and the oracle's shortest path, and ``results.json``: every figure printed,
   with the commit, command, package versions and date that produced it.

    python examples/main_job.py [--steps 20000] [--episodes 20] [--out outputs/main_job]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env

import gym_ptp  # noqa: F401  (registers the envs)
from gym_ptp import geometry
from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.common.provenance import provenance
from sb3_ptp.planning import PaperCEM, SubgoalSpace
from sb3_ptp.planning.plotting import plot_pointmass_plan

TRAIN_ID = "ptp/PointmassUWall-v0"
TEST_ID = "ptp/PointmassUWall-Test-v0"
SEGMENT_STEPS = 25


def train(steps: int, seed: int, out: Path) -> TDM:
    """Train a TDM on the training distribution and save it under ``out``."""
    env = make_vec_env(TRAIN_ID, n_envs=1, seed=seed)
    model = TDM(
        "MultiInputPolicy",
        env,
        max_tau=SEGMENT_STEPS,
        seed=seed,
        tensorboard_log=str(out / "tensorboard"),
    )
    model.learn(steps, progress_bar=True, tb_log_name="tdm")
    model.save(out / "tdm_pointmass")
    return model


def planned_episode(planner: PlanningWrapper, seed: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """Run one test-task episode with the planner; return the path, goal and success."""
    env = make_vec_env(TEST_ID, n_envs=1, seed=seed)
    obs = env.reset()
    goal = obs["desired_goal"][0].copy()
    path = [obs["achieved_goal"][0].copy()]
    episode_start = np.array([True])
    while True:
        action, _ = planner.predict(obs, episode_start=episode_start, deterministic=True)
        obs, _, done, infos = env.step(action)
        episode_start = done
        if done[0]:
            path.append(infos[0]["terminal_observation"]["achieved_goal"])
            return np.array(path), goal, bool(infos[0]["is_success"])
        path.append(obs["achieved_goal"][0].copy())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="TDM training env steps")
    parser.add_argument("--episodes", type=int, default=20, help="test episodes per method")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--out", default="outputs/main_job")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    start = time.perf_counter()
    model = train(args.steps, args.seed, out)
    train_seconds = time.perf_counter() - start

    test_env = make_vec_env(TEST_ID, n_envs=1, seed=1000 + args.seed)
    model_free = evaluate_goal_policy(
        model,
        test_env,
        args.episodes,
        tau_mode="fixed",
        tau=SEGMENT_STEPS,
        seed=1000 + args.seed,
    )
    paper = PlanningWrapper(
        model,
        planner=PaperCEM(n_segments=4, segment_steps=SEGMENT_STEPS),
        space=SubgoalSpace(is_valid=geometry.is_valid_state),
        seed=args.seed,
    )
    scheduled = evaluate_goal_policy(paper, test_env, args.episodes, seed=1000 + args.seed)
    planner = PlanningWrapper(
        model, space=SubgoalSpace(is_valid=geometry.is_valid_state), seed=args.seed
    )
    planned = evaluate_goal_policy(planner, test_env, args.episodes, seed=1000 + args.seed)
    graph = PlanningWrapper(model, planner="graph", seed=args.seed)
    searched = evaluate_goal_policy(graph, test_env, args.episodes, seed=1000 + args.seed)

    # Picture: the first successful one of up to 5 fresh test episodes (or the 5th).
    for attempt in range(5):
        path, goal, success = planned_episode(planner, seed=2000 + 10 * args.seed + attempt)
        if success:
            break
    oracle = geometry.shortest_path(path[0], goal)
    picture = out / "planned_episode.png"
    plot_pointmass_plan(
        path,
        planner.episode_plans[0],
        goal=goal,
        filename=picture,
        title=f"Planning TDM after {args.steps} steps: {'success' if success else 'failure'}",
        reference_path=oracle.waypoints,
    )

    print(f"\ntrained TDM for {args.steps} env steps in {train_seconds:.0f} s")
    print(f"test task, {args.episodes} episodes each:")
    print(
        f"  without planning (MF TDM, tau 25..0): success {model_free['success_rate']:.0%}, "
        f"mean final distance {model_free['final_distance']:.2f}"
    )
    runs = (
        ("the paper's schedule (K=4, T=25)", scheduled, paper),
        ("CEM (defaults)", planned, planner),
        ("graph (defaults)", searched, graph),
    )
    for name, scores, wrapper in runs:
        print(
            f"  with {name} planning: success {scores['success_rate']:.0%}, mean final "
            f"distance {scores['final_distance']:.2f}, "
            f"{1000 * wrapper.stats.seconds / wrapper.stats.plans:.0f} ms per plan"
        )
    results = {
        "settings": vars(args),
        "train_s": round(train_seconds, 1),
        "test_episodes": args.episodes,
        "success": {
            "mf_tdm_short": model_free["success_rate"],
            **{
                key: scores["success_rate"]
                for key, (_, scores, _) in zip(("paper", "cem", "graph"), runs)
            },
        },
        "plan_ms": {
            key: 1000 * wrapper.stats.seconds / wrapper.stats.plans
            for key, (_, _, wrapper) in zip(("paper", "cem", "graph"), runs)
        },
        "provenance": provenance(),
    }
    (out / "results.json").write_text(json.dumps(results, indent=2))
    print(f"results:     {out / 'results.json'}")
    print(f"model:       {out / 'tdm_pointmass.zip'}")
    print(f"TensorBoard: {out / 'tensorboard'}")
    print(f"picture:     {picture}")


if __name__ == "__main__":
    main()
