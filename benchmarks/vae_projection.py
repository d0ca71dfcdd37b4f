"""How well a VAE's projection ``project(z) = encode_mean(decode(z))`` (paper Section 4)
puts latents back on the images' manifold, on the image pointmass.

The manifold is known here: the latents of rendered frames on a grid of valid positions.
For each VAE the script measures, in latent units,

- the round trip: ``|project(z) - z|`` for latents of real frames (0 for a perfect VAE),
  and how often ``project(z)``'s nearest real latent is ``z``'s own frame;
- CEM's starting points, drawn from the VAE's latent prior as the PTP planner draws them:
  their distance to the nearest real latent before and after 1 .. ``--rounds``
  projections;
- real latents perturbed by a share of the prior's std, before and after one projection.

A projection that helps planning brings the prior's draws near real latents and leaves
real latents where they are.

    MUJOCO_GL=egl .venv/bin/python benchmarks/vae_projection.py outputs/ptp15/vae \\
        --out benchmarks/results/vae_projection.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import gym_ptp  # noqa: F401  (registers the ids)
from gym_ptp import geometry
from sb3_ptp.common.provenance import provenance
from sb3_ptp.vae import ConvVAE

ENV_ID = "ptp/PointmassUWall-Image-v0"


def manifold_latents(vae: ConvVAE, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Valid positions on a grid and the latents of their rendered frames."""
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    axis = np.arange(geometry.ARENA_LOW, geometry.ARENA_HIGH + 1e-9, spacing)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    grid = grid[geometry.is_valid_state(grid)]
    scene = env.unwrapped.scene  # type: ignore[attr-defined]
    latents = vae.embed(np.stack([scene.observation(point) for point in grid]))
    env.close()
    return grid, latents


def nearest(points: np.ndarray, latents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each point to its nearest real latent, and that latent's index."""
    distances = np.linalg.norm(points[:, None] - latents[None], axis=-1)
    return distances.min(axis=1), distances.argmin(axis=1)


def percentiles(values: np.ndarray) -> dict[str, float]:
    return {f"p{q}": round(float(np.percentile(values, q)), 3) for q in (10, 50, 90)}


def measure(vae: ConvVAE, spacing: float, samples: int, rounds: int, seed: int) -> dict:
    grid, latents = manifold_latents(vae, spacing)
    rng = np.random.default_rng(seed)
    projected = vae.project(latents)
    _, own = nearest(projected, latents)
    own_spacing = np.sort(np.linalg.norm(latents[:, None] - latents[None], axis=-1), axis=1)[:, 1]
    prior = vae.prior_mean + vae.prior_std * rng.standard_normal((samples, latents.shape[1]))
    draws = {"0": percentiles(nearest(prior, latents)[0])}
    for round_ in range(1, rounds + 1):
        prior = vae.project(prior)
        draws[str(round_)] = percentiles(nearest(prior, latents)[0])
    perturbed = {}
    for share in (0.1, 0.3, 0.6):
        rows = latents[rng.integers(len(latents), size=samples)]
        noisy = rows + share * vae.prior_std * rng.standard_normal(rows.shape)
        perturbed[str(share)] = {
            "before": percentiles(nearest(noisy, latents)[0]),
            "projected": percentiles(nearest(vae.project(noisy), latents)[0]),
        }
    return {
        "frames": len(grid),
        "grid_spacing": spacing,
        "neighbour_latent_distance": percentiles(own_spacing),
        "round_trip_distance": percentiles(np.linalg.norm(projected - latents, axis=1)),
        "round_trip_keeps_its_frame": round(float(np.mean(own == np.arange(len(latents)))), 3),
        "prior_draws_to_manifold_by_projections": draws,
        "perturbed_to_manifold": perturbed,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("vaes", nargs="+", help="paths of saved VAEs (ConvVAE.save)")
    parser.add_argument("--spacing", type=float, default=0.125)
    parser.add_argument("--samples", type=int, default=500)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    results = {"settings": vars(args), "vaes": {}}
    for path in args.vaes:
        result = measure(ConvVAE.load(path), args.spacing, args.samples, args.rounds, args.seed)
        results["vaes"][path] = result
        print(json.dumps({"vae": path, **result}), flush=True)
    results["provenance"] = provenance()
    Path(args.out).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
