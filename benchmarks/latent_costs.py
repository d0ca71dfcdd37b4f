"""Costs of the image pipeline, each next to its floor measured in the same process.

- The latent goal wrapper's step against the bare image env's step plus one encoder
  forward of the new image (what the wrapper cannot avoid).
- PTP's replanning (CEM with projection) against the time spent inside the projection
  (decode and encode) and the value function for the same candidates.
- VAE training throughput (images per second over the training split).

    .venv/bin/python benchmarks/latent_costs.py --steps 300 --plans 10
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env

import gym_ptp  # noqa: F401  (registers the ids)
from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.vae import ConvVAE, VAEConfig, collect_dataset, train_vae
from sb3_ptp.vae.wrapper import LatentGoalWrapper

ENV_ID = "ptp/PointmassUWall-Image-v0"


def step_costs(vae: ConvVAE, steps: int, seed: int) -> dict[str, float]:
    """Seconds per step: bare env, bare env + encoder forward, and the wrapper."""
    bare = gym.make(ENV_ID)
    wrapped = LatentGoalWrapper(gym.make(ENV_ID), vae)
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, 2)).astype(np.float32)
    timings = {"bare_s": 0.0, "bare_plus_encode_s": 0.0, "wrapper_s": 0.0}
    for name in timings:
        env = wrapped if name == "wrapper_s" else bare
        env.reset(seed=seed)
        started = time.perf_counter()
        for action in actions:
            obs, _, _, truncated, _ = env.step(action)
            if name == "bare_plus_encode_s":
                vae.embed(obs["observation"][None])
            if truncated:
                env.reset()
        timings[name] = (time.perf_counter() - started) / steps
    timings["wrapper_over_floor"] = timings["wrapper_s"] / timings["bare_plus_encode_s"]
    return timings


def planning_costs(vae: ConvVAE, plans: int, seed: int) -> dict[str, float]:
    """Seconds per PTP plan, and the part inside projection and value."""
    env = make_vec_env(
        ENV_ID, n_envs=1, seed=seed, wrapper_class=LatentGoalWrapper, wrapper_kwargs=dict(vae=vae)
    )
    model = TDM("MultiInputPolicy", env, max_tau=25, learning_starts=1000, seed=seed)
    model.learn(1200)  # a filled buffer (seen states) and trained-for-a-moment networks
    projection = {"seconds": 0.0}

    def project(latents: np.ndarray) -> np.ndarray:
        started = time.perf_counter()
        result = vae.project(latents)
        projection["seconds"] += time.perf_counter() - started
        return result

    planner = PlanningWrapper(
        model, project=project, init_mean=vae.prior_mean, init_std=vae.prior_std, seed=seed
    )
    obs = env.reset()
    single = {key: value[0] for key, value in obs.items()}
    planner.plan_by_steps(single)  # warm-up
    projection["seconds"] = 0.0
    total = value = 0.0
    for _ in range(plans):
        plan = planner.plan_by_steps(single)
        total += plan.seconds
        value += plan.value_seconds
    floor = projection["seconds"] + value
    return {
        "plan_s": total / plans,
        "project_s": projection["seconds"] / plans,
        "value_s": value / plans,
        "plan_over_floor": total / floor,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="timed env steps per variant")
    parser.add_argument("--plans", type=int, default=10, help="timed replannings")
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
        "vae_images_per_s": history.images_per_second,
        "step": step_costs(vae, args.steps, args.seed),
        "planning": planning_costs(vae, args.plans, args.seed),
        "torch": th.__version__,
        "machine": platform.processor() or platform.machine(),
    }
    print(json.dumps(result, indent=2))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
