"""Costs of the image pipeline, each next to its floor measured in the same process.

- The latent goal wrapper's step against the bare image env's step plus one encoder
  forward of the new image (what the wrapper cannot avoid), with one env
  (``LatentGoalWrapper``) and with ``--n-envs`` envs of a VecEnv
  (``VecLatentGoalWrapper``, the benchmarks' wrapper: one batched forward of all new
  images). The three variants take turns for ``--rounds`` rounds of ``--steps`` steps,
  so that load from other processes hits them alike; the ratio reported is the median of
  the rounds' ratios.
- PTP's replanning (CEM with projection) against its floor: the bare passes it cannot
  avoid, i.e. the same decode-and-encode and value calls on the same candidates, recorded
  during the plans and replayed outside the planner.
- VAE training: seconds and images per second over the training split.

    .venv/bin/python benchmarks/latent_costs.py --steps 200 --rounds 5 --plans 5
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

import gym_ptp  # noqa: F401  (registers the ids)
from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.common.provenance import provenance
from sb3_ptp.planning import PriorStart, StepCEM, SubgoalSpace
from sb3_ptp.vae import ConvVAE, VAEConfig, collect_dataset, train_vae
from sb3_ptp.vae.wrapper import LatentGoalWrapper, VecLatentGoalWrapper

ENV_ID = "ptp/PointmassUWall-Image-v0"


def alternating_rounds(
    variants: dict[str, Callable[[], None]], rounds: int, steps: int
) -> dict[str, Any]:
    """Seconds per step of each variant (each call runs ``steps`` steps), the variants
    taking turns for ``rounds`` rounds so that load from other processes hits them alike;
    medians over rounds, and the median of the rounds' wrapper/floor ratios (the last
    variant over the one before it)."""
    per_round: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(rounds):
        for name, run_steps in variants.items():
            started = time.perf_counter()
            run_steps()
            per_round[name].append((time.perf_counter() - started) / steps)
    *_, floor, wrapper = variants
    ratios = np.array(per_round[wrapper]) / np.array(per_round[floor])
    return {
        **{name: float(np.median(values)) for name, values in per_round.items()},
        "wrapper_over_floor": float(np.median(ratios)),
        "wrapper_over_floor_range": [float(ratios.min()), float(ratios.max())],
        "per_round_s": per_round,
    }


def step_costs(vae: ConvVAE, steps: int, rounds: int, seed: int) -> dict[str, Any]:
    """One env: the bare env's step, the bare step + one encoder forward of the new image
    (the floor), and ``LatentGoalWrapper``'s step."""
    bare = gym.make(ENV_ID)
    wrapped = LatentGoalWrapper(gym.make(ENV_ID), vae)
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, 2)).astype(np.float32)

    def run(env: gym.Env, encode: bool) -> Callable[[], None]:
        def run_steps() -> None:
            env.reset(seed=seed)
            for action in actions:
                obs, _, _, truncated, _ = env.step(action)
                if encode:
                    vae.embed(obs["observation"][None])
                if truncated:
                    env.reset()

        return run_steps

    variants = {
        "bare_s": run(bare, encode=False),
        "bare_plus_encode_s": run(bare, encode=True),
        "wrapper_s": run(wrapped, encode=False),
    }
    return alternating_rounds(variants, rounds, steps)


def vec_step_costs(vae: ConvVAE, n_envs: int, steps: int, rounds: int, seed: int) -> dict[str, Any]:
    """``n_envs`` envs of a DummyVecEnv, per VecEnv step: the bare step, the bare step +
    one batched encoder forward of the ``n_envs`` new images (the floor), and
    ``VecLatentGoalWrapper``'s step (the benchmarks' wrapper)."""
    bare = make_vec_env(ENV_ID, n_envs=n_envs, seed=seed)
    wrapped = VecLatentGoalWrapper(make_vec_env(ENV_ID, n_envs=n_envs, seed=seed), vae)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps, n_envs, 2)).astype(np.float32)

    def run(env: VecEnv, encode: bool) -> Callable[[], None]:
        def run_steps() -> None:
            env.reset()
            for action in actions:  # a VecEnv resets an env whose episode ended itself
                obs, _, _, _ = env.step(action)
                if encode:
                    vae.embed(obs["observation"])  # type: ignore[index]

        return run_steps

    variants = {
        "bare_s": run(bare, encode=False),
        "bare_plus_encode_s": run(bare, encode=True),
        "wrapper_s": run(wrapped, encode=False),
    }
    return {"n_envs": n_envs, **alternating_rounds(variants, rounds, steps)}


Call = tuple[Callable[..., Any], tuple[np.ndarray, ...]]


class CallRecorder:
    """Wraps functions so that each outermost call's arguments (copies) are kept for a
    replay: a wrapped function that calls another (TDM's ``steps`` calls its ``values``)
    is replayed once, with what it calls inside. ``copy_seconds`` is the time the copies
    took (not part of the work recorded)."""

    def __init__(self) -> None:
        self.calls: list[Call] = []
        self.copy_seconds = 0.0
        self._inside = False

    def wrap(self, function: Callable[..., Any]) -> Callable[..., Any]:
        def recorded(*args: Any) -> Any:
            if self._inside:
                return function(*args)
            started = time.perf_counter()
            self.calls.append((function, tuple(np.array(arg, copy=True) for arg in args)))
            self.copy_seconds += time.perf_counter() - started
            self._inside = True
            try:
                return function(*args)
            finally:
                self._inside = False

        return recorded

    def clear(self) -> None:
        self.calls.clear()
        self.copy_seconds = 0.0

    def replay_seconds(self) -> float:
        """Seconds the recorded calls take when made again directly, one after another
        (recording nothing meanwhile)."""
        calls, self._inside = list(self.calls), True
        try:
            started = time.perf_counter()
            for function, args in calls:
                function(*args)
            return time.perf_counter() - started
        finally:
            self._inside = False


def planning_costs(vae: ConvVAE, plans: int, seed: int) -> dict[str, float]:
    """Seconds per PTP plan, and per plan of its floor: its projection and value calls
    (same candidates) made again outside the planner."""
    env = make_vec_env(
        ENV_ID, n_envs=1, seed=seed, wrapper_class=LatentGoalWrapper, wrapper_kwargs=dict(vae=vae)
    )
    model = TDM("MultiInputPolicy", env, max_tau=25, learning_starts=1000, seed=seed)
    model.learn(1200)  # a filled buffer (seen states) and trained-for-a-moment networks
    projections, values = CallRecorder(), CallRecorder()
    # CEM by step counts from the latent prior, every candidate projected (as
    # latent_planner_kwargs(vae, "cem") sets it up, with the projection recorded)
    cem = StepCEM(start=PriorStart(mean=vae.prior_mean, std=vae.prior_std))
    space = SubgoalSpace(project=projections.wrap(vae.project))
    planner = PlanningWrapper(model, planner=cem, space=space, seed=seed)
    adapter = planner.value
    adapter.values = values.wrap(adapter.values)  # type: ignore[method-assign]
    adapter.steps = values.wrap(adapter.steps)  # type: ignore[method-assign]
    single = {key: value[0] for key, value in env.reset().items()}
    cem.plan(single, None, 0, None)  # warm-up
    projections.clear()
    values.clear()
    started = time.perf_counter()
    for _ in range(plans):
        cem.plan(single, None, 0, None)
    copies = projections.copy_seconds + values.copy_seconds
    plan_s = (time.perf_counter() - started - copies) / plans
    project_s = projections.replay_seconds() / plans
    value_s = values.replay_seconds() / plans
    return {
        "plan_s": plan_s,
        "project_s": project_s,
        "value_s": value_s,
        "projected_candidates_per_plan": sum(len(args[0]) for _, args in projections.calls) / plans,
        "plan_over_floor": plan_s / (project_s + value_s),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="timed env steps per round")
    parser.add_argument("--rounds", type=int, default=5, help="rounds of the step variants")
    parser.add_argument("--plans", type=int, default=5, help="timed replannings")
    parser.add_argument("--n-envs", type=int, default=4, help="envs of the VecEnv variant")
    parser.add_argument("--samples", type=int, default=2000, help="VAE training data")
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="benchmarks/results/latent_costs.json")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    th.manual_seed(args.seed)
    data = collect_dataset(gym.make(ENV_ID), args.samples, seed=args.seed, progress_bar=False)
    vae = ConvVAE(VAEConfig(action_dim=2, dynamics_weight=1.0))
    history = train_vae(vae, data, epochs=args.epochs, progress_bar=False, seed=args.seed)
    result = {
        "settings": vars(args),
        "vae_training_s": history.seconds,
        "vae_images_per_s": history.images_per_second,
        "step": step_costs(vae, args.steps, args.rounds, args.seed),
        "vec_step": vec_step_costs(vae, args.n_envs, args.steps, args.rounds, args.seed),
        "planning": planning_costs(vae, args.plans, args.seed),
        "torch": th.__version__,
        "machine": platform.processor() or platform.machine(),
    }
    short = {
        name: {key: value for key, value in result[name].items() if key != "per_round_s"}
        for name in ("step", "vec_step")
    }
    print(json.dumps({**result, **short}, indent=2))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    result["provenance"] = provenance()
    Path(args.out).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
