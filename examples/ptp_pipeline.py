"""Planning from pixels on the image pointmass, end to end on a small budget (paper Section 4).

1. Collect VAE data from ``ptp/PointmassUWall-Image-v0``: (o_t, a_t, o_t+1) image
   triples with their true states.
2. Train the convolutional VAE with the linear latent dynamics term (Eq. 5).
3. Train a TDM on latents (``LatentGoalWrapper``: observation and goals are encoder
   means; rewards are true-state distances, Eq. 2, or latent distances, Eq. 4).
4. Evaluate on the image test task, with the benchmarks' settings (the planners'
   tolerances calibrated to the latent TDM's error floor): the TDM alone, PTP as the
   paper runs it (every CEM candidate projected through decode-then-encode, CEM started
   from the VAE's latent prior), PTP with CEM started from the shortest path over the
   replay buffer's latents (the variant that solves the task in the benchmarks), that
   CEM without projection (the paper's ablation), and CEM over a flow fit on the replay
   buffer's latents in place of prior and projection (the paper's Section 6 future work).
5. Pictures: reconstructions, latents coloured by true position, and a test episode of
   the graph-started PTP with its decoded sub-goals.

    python examples/ptp_pipeline.py [--samples 10000] [--epochs 15] [--steps 30000]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env

import gym_ptp  # noqa: F401  (registers the envs)
from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.planning import GraphStart
from sb3_ptp.vae import (
    ConvVAE,
    VAEConfig,
    VAEDataset,
    collect_dataset,
    latent_planner_kwargs,
    train_vae,
)
from sb3_ptp.vae.plotting import (
    plot_latents_by_position,
    plot_planned_subgoals,
    plot_reconstructions,
)
from sb3_ptp.vae.wrapper import LatentGoalWrapper

TRAIN_ID = "ptp/PointmassUWall-Image-v0"
TEST_ID = "ptp/PointmassUWall-Image-Test-v0"
MAX_TAU = 25


def latent_env(env_id: str, vae: ConvVAE, reward: str, seed: int) -> Any:
    return make_vec_env(
        env_id,
        n_envs=1,
        seed=seed,
        wrapper_class=LatentGoalWrapper,
        wrapper_kwargs=dict(vae=vae, reward=reward),
    )


def nearest_positions(latents: np.ndarray, known: np.ndarray, states: np.ndarray) -> np.ndarray:
    """True positions of the dataset images whose latents lie nearest (for the map)."""
    if len(latents) == 0:
        return np.empty((0, 2))
    distances = ((latents[:, None, :] - known[None]) ** 2).sum(axis=-1)
    return states[distances.argmin(axis=1)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10_000, help="VAE data samples")
    parser.add_argument("--epochs", type=int, default=15, help="VAE epochs")
    parser.add_argument("--dynamics-weight", type=float, default=1.0, help="Eq. 5 weight")
    parser.add_argument("--steps", type=int, default=30_000, help="TDM env steps")
    parser.add_argument("--reward", default="state", choices=["state", "latent"])
    parser.add_argument("--episodes", type=int, default=10, help="test episodes per method")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="outputs/ptp_pipeline")
    args = parser.parse_args()
    out = Path(args.out)
    th.manual_seed(args.seed)
    times: dict[str, float] = {}

    started = time.perf_counter()
    data_path = out / "vae_data.npy"
    if data_path.exists():
        dataset = VAEDataset.load(data_path)
    else:
        env = gym.make(TRAIN_ID)
        dataset = collect_dataset(env, args.samples, seed=args.seed)
        dataset.save(data_path)
        env.close()
    times["data"] = time.perf_counter() - started

    started = time.perf_counter()
    vae = ConvVAE(VAEConfig(action_dim=dataset.action_dim, dynamics_weight=args.dynamics_weight))
    history = train_vae(vae, dataset, epochs=args.epochs, tensorboard_log=out / "tensorboard")
    vae_path = vae.save(out / "vae")
    times["vae"] = time.perf_counter() - started

    started = time.perf_counter()
    env = latent_env(TRAIN_ID, vae, args.reward, args.seed)
    model = TDM(
        "MultiInputPolicy",
        env,
        max_tau=MAX_TAU,
        seed=args.seed,
        tensorboard_log=str(out / "tensorboard"),
    )
    model.learn(args.steps, progress_bar=True, tb_log_name="tdm_latent")
    model.save(out / "tdm_latent")
    times["tdm"] = time.perf_counter() - started

    started = time.perf_counter()
    test_env = latent_env(TEST_ID, vae, args.reward, 1000 + args.seed)
    seed = 1000 + args.seed
    results = {
        "TDM alone (tau 25..0)": evaluate_goal_policy(
            model, test_env, args.episodes, tau_mode="fixed", tau=MAX_TAU, seed=seed
        )
    }
    # CEM by the TDM's step counts (its tolerances calibrated on the replay buffer's latents)
    planners = {
        "PTP from the latent prior (the paper's)": PlanningWrapper(
            model, seed=args.seed, **latent_planner_kwargs(vae, "cem")
        ),
        "PTP from the graph's path": PlanningWrapper(
            model, seed=args.seed, **latent_planner_kwargs(vae, "cem", GraphStart)
        ),
        "the same CEM without projection": PlanningWrapper(
            model,
            seed=args.seed,
            **latent_planner_kwargs(vae, "cem", GraphStart, projected=False),
        ),
        # a flow of the replay buffer's latents, fit when the wrapper binds its space
        "PTP from a flow of the seen latents": PlanningWrapper(
            model, seed=args.seed, **latent_planner_kwargs(vae, "cem", density="fit")
        ),
    }
    for name, planner in planners.items():
        results[name] = evaluate_goal_policy(planner, test_env, args.episodes, seed=seed)
    times["evaluation"] = time.perf_counter() - started

    # Pictures
    images = np.ascontiguousarray(dataset.samples["image"][:8])
    plot_reconstructions(vae, images, out / "reconstructions.png")
    sample = np.sort(np.random.default_rng(0).choice(len(dataset), min(2000, len(dataset))))
    latents = vae.embed(np.ascontiguousarray(dataset.samples["image"][sample]))
    states = np.asarray(dataset.samples["state"][sample])
    plot_latents_by_position(latents, states, out / "latents_by_position.png")
    ptp = planners["PTP from the graph's path"]
    episode_env = latent_env(TEST_ID, vae, args.reward, 2000 + args.seed)
    obs = episode_env.reset()
    ptp.reset()
    path, done, info = [], False, {}
    while not done:
        action, _ = ptp.predict(obs)
        obs, _, dones, infos = episode_env.step(action)
        info, done = infos[0], bool(dones[0])
        path.append(info["state_achieved_goal"])
    plans = ptp.episode_plans[0]  # the finished episode (no predict since)
    positions = [nearest_positions(plan.subgoals, latents, states) for plan in plans]
    success = bool(info.get("is_success", False))
    plot_planned_subgoals(
        vae,
        np.asarray(path),
        plans,
        np.asarray(info["state_desired_goal"]),
        positions,
        out / "planned_subgoals.png",
        title=f"PTP after {args.steps} steps: {'success' if success else 'failure'}",
    )

    last = history.held_out[-1]
    print(
        f"\nVAE: {len(dataset)} samples, {len(history.held_out)} epochs in {times['vae']:.0f} s "
        f"({history.images_per_second:.0f} images/s), held-out loss {last['loss']:.0f} "
        f"(reconstruction {last['reconstruction']:.0f}, KL {last['kl']:.1f}"
        + (f", dynamics {last['dynamics']:.3f})" if "dynamics" in last else ")")
    )
    print(f"TDM on latents ({args.reward} reward): {args.steps} env steps in {times['tdm']:.0f} s")
    print(f"image test task, {args.episodes} episodes each:")
    for name, scores in results.items():
        print(
            f"  {name}: success {scores['success_rate']:.0%}, "
            f"mean final distance {scores['final_distance']:.2f}"
        )
    print(f"times (s): {', '.join(f'{k} {v:.0f}' for k, v in times.items())}")
    for name in (
        "vae_data.npy",
        vae_path.name,
        "tdm_latent.zip",
        "tensorboard",
        "reconstructions.png",
        "latents_by_position.png",
        "planned_subgoals.png",
    ):
        print(f"  {out / name}")


if __name__ == "__main__":
    main()
