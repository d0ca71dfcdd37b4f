"""How linear a VAE's latent dynamics is (what Eq. 5's term asks of it), for several VAEs.

On fresh image triples ``(o_t, a_t, o_t+1)`` of the VAE's env, the best linear one-step
model ``z_t+1 ~ A z_t + B a_t + c`` is fitted by least squares on most of them; on the rest
its mean squared residual is compared with the mean squared step ``|z_t+1 - z_t|^2``: a
ratio near 1 means the linear model predicts hardly more than "no change". Also reported:
the VAE's own learned map's error (``linear_dynamics_loss``; untrained with weight 0).
Prints and writes JSON.

    .venv/bin/python benchmarks/latent_linearity.py outputs/ptp26/vae_dyn1 outputs/ptp26/vae_dyn0 \\
        --out benchmarks/results/latent_linearity.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th

import gym_ptp  # noqa: F401  (registers the ids)
from sb3_ptp.common.provenance import provenance
from sb3_ptp.vae import ConvVAE, collect_dataset
from sb3_ptp.vae.model import linear_dynamics_loss


def linearity(vae: ConvVAE, samples: np.ndarray, fit_fraction: float) -> dict[str, float]:
    """Held-out residual of the least-squares linear one-step model against the step size."""
    latents, next_latents = vae.embed(samples["image"]), vae.embed(samples["next_image"])
    actions = samples["action"].astype(np.float64)
    inputs = np.concatenate([latents, actions, np.ones((len(latents), 1))], axis=1)
    fit = int(fit_fraction * len(latents))
    weights, *_ = np.linalg.lstsq(inputs[:fit], next_latents[:fit], rcond=None)
    residual = float(((inputs[fit:] @ weights - next_latents[fit:]) ** 2).sum(1).mean())
    step = float(((next_latents[fit:] - latents[fit:]) ** 2).sum(1).mean())
    result = dict(least_squares_residual=residual, step=step, residual_over_step=residual / step)
    if vae.dynamics is not None:
        with th.no_grad():
            learned = linear_dynamics_loss(
                th.as_tensor(latents[fit:]),
                th.as_tensor(samples["action"][fit:]),
                th.as_tensor(next_latents[fit:]),
                vae.dynamics,
            )
        result["learned_map_loss"] = float(learned)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("vaes", nargs="+", help="VAE paths (ConvVAE.save)")
    parser.add_argument("--env-id", default="ptp/PointmassUWall-Image-v0")
    parser.add_argument("--samples", type=int, default=4000)
    parser.add_argument("--fit-fraction", type=float, default=0.75)
    parser.add_argument("--seed", type=int, default=123)
    parser.add_argument("--out", default="benchmarks/results/latent_linearity.json")
    args = parser.parse_args()
    env = gym.make(args.env_id)
    samples = collect_dataset(env, args.samples, seed=args.seed, progress_bar=False).samples
    env.close()
    results = {}
    for path in args.vaes:
        vae = ConvVAE.load(Path(path))
        results[path] = {
            "dynamics_weight": vae.config.dynamics_weight,
            **linearity(vae, samples, args.fit_fraction),
        }
        print(path, json.dumps(results[path]))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(
        json.dumps({"settings": vars(args), "vaes": results, "provenance": provenance()}, indent=2)
    )


if __name__ == "__main__":
    main()
