"""The main job on a small default (README's first command).

For now: roll the shortest-path oracle out on the pointmass long-horizon test task,
save a PNG of the map with walls, start, goal and path, and a GIF of the image
observations the agent would see.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import imageio.v3 as iio
import numpy as np

import gym_ptp  # noqa: F401  (registers the envs)
from gym_ptp import geometry
from gym_ptp.plotting import plot_pointmass_episode


def run_oracle_episode(seed: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], dict]:
    """One test-task episode of the oracle in the image env; returns positions, goal,
    observation images and the last info."""
    env = gym.make("ptp/PointmassUWall-Image-Test-v0")
    obs, info = env.reset(seed=seed)
    goal = info["state_desired_goal"]
    positions, frames = [info["state_observation"]], [obs["observation"]]
    done = False
    while not done:
        action = geometry.oracle_action(positions[-1], goal)
        obs, _, terminated, truncated, info = env.step(action)
        positions.append(info["state_observation"])
        frames.append(obs["observation"])
        reached = np.allclose(positions[-1], goal, atol=1e-5)
        done = terminated or truncated or reached
    env.close()
    return np.array(positions), goal, frames, info


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="outputs/main_job")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    positions, goal, frames, info = run_oracle_episode(args.seed)
    path = geometry.shortest_path(positions[0], goal)
    png = plot_pointmass_episode(
        positions, goal, str(out / "oracle_episode.png"),
        title=f"oracle: {len(positions) - 1} steps (bound {path.min_steps()})",
        reference_path=path.waypoints,
    )
    gif = out / "oracle_observations.gif"
    big = [np.kron(frame, np.ones((4, 4, 1), dtype=np.uint8)) for frame in frames]
    iio.imwrite(gif, big, duration=80, loop=0)
    print(f"oracle reached the goal: {bool(info['is_success'])} in {len(positions) - 1} steps "
          f"(shortest path {path.length:.2f} units, at least {path.min_steps()} steps)")
    print(f"map with path:      {png}")
    print(f"observation GIF:    {gif}")


if __name__ == "__main__":
    main()
