"""The planner on a goal env this project did not write: Gymnasium-Robotics' PointMaze.

A TDM (``max_tau=25``) trains on ``PointMaze_UMaze-v3`` (random start and goal cells,
300-step episodes, a 4-D observation with velocities and a 2-D goal, unbounded goal
space), then each evaluation runs on the long way round the U: start in one end cell,
goal in the other. The TDM alone (tau 25..0, restarting) is compared with the CEM and
graph planners at their defaults, given only what the env does not say: the goal
bounds of the maze's free area (for CEM) and how a sub-goal becomes an observation
(position, zero velocity). The graph's nodes and CEM's seen states come from the TDM's
own replay buffer. Needs the ``pointmaze`` extra (``pip install -e ".[pointmaze]"``).

    .venv/bin/python benchmarks/pointmaze_planning.py --steps 50000 --episodes 50
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.common.provenance import provenance
from sb3_ptp.planning import GraphPlanner, StepCEM, SubgoalSpace

ENV_ID = "PointMaze_UMaze-v3"
#: the U's two ends (row, column of the maze map) and the free area's bounds
START_CELL, GOAL_CELL = (3, 1), (1, 1)
FREE_LOW, FREE_HIGH = np.array([-1.5, -1.5]), np.array([1.5, 1.5])
SHORT_TAU = 25


class MazeTask(gym.Wrapper):
    """``info["is_success"]`` from PointMaze's ``info["success"]``; with ``long=True``
    every reset starts in one end of the U with the goal in the other."""

    def __init__(self, env: gym.Env, long: bool = False) -> None:
        super().__init__(env)
        self.long = long

    def reset(self, **kwargs: Any):
        if self.long:
            kwargs["options"] = {"reset_cell": START_CELL, "goal_cell": GOAL_CELL}
        obs, info = self.env.reset(**kwargs)
        return obs, {**info, "is_success": bool(info.get("success", False))}

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "is_success": bool(info["success"])}


def register_pointmaze() -> None:
    """Register Gymnasium-Robotics' envs, or exit naming the extra that installs them."""
    try:
        import gymnasium_robotics
    except ModuleNotFoundError:
        raise SystemExit(
            'PointMaze comes with Gymnasium-Robotics: pip install -e ".[pointmaze]"'
        ) from None
    gym.register_envs(gymnasium_robotics)


def make_env(long: bool, seed: int):
    register_pointmaze()
    return make_vec_env(
        ENV_ID, n_envs=1, seed=seed, wrapper_class=MazeTask, wrapper_kwargs={"long": long}
    )


def subgoal_to_observation(subgoals: np.ndarray) -> np.ndarray:
    """The observation of a resting point mass at each sub-goal: position, zero velocity."""
    return np.concatenate([subgoals, np.zeros_like(subgoals)], axis=-1)


def evaluation_parts(name: str) -> dict[str, Any] | None:
    """The ``PlanningWrapper`` parts of evaluation ``name`` (None: the TDM alone), new for
    every wrapper: the planner at its defaults, told only what the env does not say."""
    if name == "alone":
        return None
    if name == "cem":
        space = SubgoalSpace(low=FREE_LOW, high=FREE_HIGH, to_observation=subgoal_to_observation)
        return dict(planner=StepCEM(), space=space)
    if name == "graph":
        return dict(
            planner=GraphPlanner(), space=SubgoalSpace(to_observation=subgoal_to_observation)
        )
    raise ValueError(f"unknown evaluation {name!r}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--save-dir", default="outputs/pointmaze")
    parser.add_argument("--out", default="benchmarks/results/pointmaze_planning.json")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    save = Path(args.save_dir)
    model_path, buffer_path = save / f"tdm_seed{args.seed}.zip", save / f"buffer{args.seed}.pkl"
    env = make_env(long=False, seed=args.seed)
    started = time.perf_counter()
    if model_path.exists() and buffer_path.exists():
        model = TDM.load(model_path, env=env)
        model.load_replay_buffer(buffer_path)
    else:
        model = TDM("MultiInputPolicy", env, max_tau=SHORT_TAU, buffer_size=200_000, seed=args.seed)
        model.learn(args.steps, progress_bar=False)
        model.save(model_path)
        model.save_replay_buffer(buffer_path)
    results: dict[str, Any] = {
        "settings": vars(args),
        "env_steps": model.num_timesteps,
        "train_or_load_s": round(time.perf_counter() - started, 1),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for task in ("long", "random"):
        for name in ("alone", "cem", "graph"):
            eval_env = make_env(long=task == "long", seed=10_000 + args.seed)
            parts = evaluation_parts(name)
            if parts is None:
                policy, extra = model, dict(tau_mode="fixed", tau=SHORT_TAU)
            else:
                policy = PlanningWrapper(model, seed=args.seed, **parts)
                extra = {}
            start = time.perf_counter()
            scores = evaluate_goal_policy(
                policy, eval_env, args.episodes, seed=10_000 + args.seed, **extra
            )
            row = {
                "eval_wall_s": round(time.perf_counter() - start, 1),
                **{key: value for key, value in scores.items() if not isinstance(value, list)},
            }
            if parts is not None:
                row["plan_ms"] = policy.stats.ms_per_plan
                row["mean_subgoals"] = policy.stats.per_plan(policy.stats.subgoals)
            results[f"{task}/{name}"] = row
            print(json.dumps({"task": task, "evaluation": name, **row}), flush=True)
            results["provenance"] = provenance()
            out.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
