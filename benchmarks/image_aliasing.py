"""How often an image env draws two different states as the same image.

The latent goal wrapper's true-state reward looks a latent's state up by the latent, and
identical images give identical latents: where the renderer draws two states alike, the
reward uses the state first seen with that image. This measures how often that happens
along random walks (the training distribution's resets, random actions, the state stamp
cleared as the encoder clears it) and how far apart such states are, for every image id
given. Prints and writes JSON.

    .venv/bin/python benchmarks/image_aliasing.py --steps 2000 \\
        --out benchmarks/results/image_aliasing.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import gym_ptp  # noqa: F401  (registers the ids)
from gym_ptp.envs.state_stamp import clear_stamp
from sb3_ptp.common.provenance import provenance


def aliasing(env_id: str, steps: int, seed: int) -> dict[str, float | int | str]:
    """Share of ``steps`` random-walk states whose (unstamped) image an earlier, different
    state already had, and the largest distance between states drawn alike."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    first_state: dict[bytes, np.ndarray] = {}
    aliased, largest = 0, 0.0
    for _ in range(steps):
        image = clear_stamp(obs["observation"]).tobytes()  # as the encoder sees it
        state = np.asarray(info["state_observation"], np.float64)
        earlier = first_state.setdefault(image, state)
        offset = float(np.linalg.norm(earlier - state))
        if offset > 0:
            aliased += 1
            largest = max(largest, offset)
        obs, _, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, info = env.reset()
    env.close()
    return {
        "env_id": env_id,
        "steps": steps,
        "distinct_images": len(first_state),
        "aliased_fraction": aliased / steps,
        "largest_offset": largest,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--env-ids",
        nargs="+",
        default=["ptp/PointmassUWall-Image-v0", "ptp/SawyerPushAndReach-Image-v0"],
    )
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="benchmarks/results/image_aliasing.json")
    args = parser.parse_args()
    results = {"settings": vars(args), "envs": []}
    for env_id in args.env_ids:
        result = aliasing(env_id, args.steps, args.seed)
        print(json.dumps(result), flush=True)
        results["envs"].append(result)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    results["provenance"] = provenance()
    Path(args.out).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
