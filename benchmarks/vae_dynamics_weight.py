"""Does a larger weight on Eq. 5 make latent distances track true ones?

Eq. 4's reward is the distance between latents; it helps a planner only where that
distance grows with the true distance. For each weight of the linear latent dynamics
term (Eq. 5), a VAE is trained from the same initial weights on the same fresh image
triples (same seed, samples and epochs), and on random pairs of rendered valid states
its latent L1 distance is compared with the true fewest steps round the walls
(``latent_step_counts.py``'s report), next to the VAE's held-out losses. Prints and writes JSON.

    .venv/bin/python benchmarks/vae_dynamics_weight.py --weights 1 10 100 --samples 20000 \\
        --epochs 10 --out benchmarks/results/vae_dynamics_weight.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import torch as th
from latent_step_counts import latent_distance_report, pair_latent_l1, state_pairs

import gym_ptp  # noqa: F401  (registers the ids)
from sb3_ptp.common.provenance import provenance
from sb3_ptp.vae import ConvVAE, VAEConfig, collect_dataset, train_vae


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=float, nargs="+", default=[1.0, 10.0, 100.0])
    parser.add_argument("--env-id", default="ptp/PointmassUWall-Image-v0")
    parser.add_argument("--samples", type=int, default=20_000, help="VAE training triples")
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--states", type=int, default=1500, help="states of the pairs")
    parser.add_argument("--pairs", type=int, default=4000)
    parser.add_argument("--seed", type=int, default=7, help="seed of the pairs")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--save-dir", default=None, help="where to save the VAEs (optional)")
    parser.add_argument("--out", default="benchmarks/results/vae_dynamics_weight.json")
    args = parser.parse_args()
    th.set_num_threads(args.threads)

    env = gym.make(args.env_id)
    dataset = collect_dataset(env, args.samples, seed=0, progress_bar=False)
    env.close()
    pairs = state_pairs(args.env_id, args.states, args.pairs, args.seed)
    results = {}
    for weight in args.weights:
        th.manual_seed(0)  # the same initial networks for every weight
        vae = ConvVAE(VAEConfig(action_dim=dataset.action_dim, dynamics_weight=weight))
        history = train_vae(vae, dataset, epochs=args.epochs, progress_bar=False)
        if args.save_dir is not None:
            vae.save(Path(args.save_dir) / f"vae_dyn{weight:g}")
        results[f"{weight:g}"] = {
            "held_out": history.held_out[-1],
            "training_s": history.seconds,
            "latent_l1": latent_distance_report(
                pair_latent_l1(vae.embed(pairs.images), pairs), pairs
            ),
        }
        row = results[f"{weight:g}"]
        print(
            f"weight {weight:g}: held-out loss {row['held_out']['loss']:.0f} (KL "
            f"{row['held_out']['kl']:.2f}); latent L1 vs true steps rank corr "
            f"{row['latent_l1']['spearman_vs_true_steps']:.2f}, medians by true steps "
            f"{row['latent_l1']['median_by_true_steps']}"
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(
        json.dumps(
            {"settings": vars(args), "weights": results, "provenance": provenance()}, indent=2
        )
    )


if __name__ == "__main__":
    main()
