"""Environment throughput: env steps/s through ``gym.make`` for every registered ``ptp/`` id,
the observation renderer's frames/s, and for MuJoCo physics envs the bare ``mj_step``
rate, so env steps/s can be read as a fraction of what the physics allows.

    python benchmarks/env_throughput.py [--seconds 3] [--out benchmarks/results/env_throughput.json]

Runs pinned to one core (when the OS allows) so figures compare across machines.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import gym_ptp  # noqa: E402
from gym_ptp.envs.rendering import OffscreenRenderer  # noqa: E402
from sb3_ptp.common.provenance import provenance


def _timed_rate(step, seconds: float) -> float:
    """Calls per second of ``step`` over about ``seconds`` (after a short warm-up)."""
    for _ in range(20):
        step()
    calls, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        for _ in range(100):
            step()
        calls += 100
    return calls / elapsed


def env_steps_per_second(env_id: str, seconds: float) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (4096, *env.action_space.shape))
    actions = actions.astype(np.float32)
    counter = [0]

    def step() -> None:
        counter[0] += 1
        _, _, terminated, truncated, _ = env.step(actions[counter[0] % len(actions)])
        if terminated or truncated:
            env.reset()

    rate = _timed_rate(step, seconds)
    env.close()
    return rate


def _scene_of(env: gym.Env) -> tuple[mujoco.MjModel, mujoco.MjData] | None:
    base = env.unwrapped
    holder = getattr(base, "scene", base)
    model, data = getattr(holder, "model", None), getattr(holder, "data", None)
    return (model, data) if isinstance(model, mujoco.MjModel) else None


def renderer_frames_per_second(env_id: str, seconds: float, size: int = 48) -> float | None:
    env = gym.make(env_id)
    env.reset(seed=0)
    scene = _scene_of(env)
    if scene is None:
        return None
    model, data = scene
    camera = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, 0)
    renderer = OffscreenRenderer(model, size, size, camera=camera)
    rate = _timed_rate(lambda: renderer.render(data), seconds)
    renderer.close()
    env.close()
    return rate


def physics_limit(env_id: str, snapshots: int = 200) -> dict | None:
    """Bare ``mj_step`` rate of the env's model on the states a random rollout visits
    (so the contact solver works as hard as in the env) and the env steps/s it allows."""
    env = gym.make(env_id)
    env.reset(seed=0)
    base = env.unwrapped
    frame_skip = getattr(base, "frame_skip", 0)
    if not frame_skip or _scene_of(env) is None:
        return None
    model, data = base.model, base.data
    kind = mujoco.mjtState.mjSTATE_INTEGRATION
    states = []
    for _ in range(snapshots):
        state = np.empty(mujoco.mj_stateSize(model, kind))
        mujoco.mj_getState(model, data, state, kind)
        states.append(state)
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    replay = mujoco.MjData(model)
    start = time.perf_counter()
    for state in states:
        mujoco.mj_setState(model, replay, state, kind)
        for _ in range(frame_skip):
            mujoco.mj_step(model, replay)
    rate = snapshots * frame_skip / (time.perf_counter() - start)
    env.close()
    return {
        "mj_step_per_s": rate,
        "frame_skip": frame_skip,
        "env_steps_per_s_limit": rate / frame_skip,
    }


def _median(values: list[float]) -> float:
    return float(np.median(values))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="per env and measure")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument(
        "--ids",
        nargs="+",
        default=sorted(gym_ptp.ENV_SPECS),
        help="env ids to measure (default: every registered id)",
    )
    parser.add_argument("--out", default="benchmarks/results/env_throughput.json")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

    results = {
        "machine": {
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "mujoco": mujoco.__version__,
            "pinned_to_one_core": True,
        },
        "envs": {},
    }
    for env_id in args.ids:
        # Env and physics are measured interleaved, three rounds, medians reported, so
        # that load from other processes hits both alike.
        env_rates, physics_runs = [], []
        for _ in range(args.rounds):
            env_rates.append(env_steps_per_second(env_id, args.seconds / args.rounds))
            physics = physics_limit(env_id)
            if physics is not None:
                physics_runs.append(physics)
        entry = {"env_steps_per_s": _median(env_rates)}
        fps = renderer_frames_per_second(env_id, args.seconds)
        if fps is not None:
            entry["renderer_48x48_frames_per_s"] = fps
        if physics_runs:
            rate = _median([run["mj_step_per_s"] for run in physics_runs])
            limit = rate / physics_runs[0]["frame_skip"]
            entry.update(
                mj_step_per_s=rate,
                frame_skip=physics_runs[0]["frame_skip"],
                env_steps_per_s_limit=limit,
            )
            entry["fraction_of_physics_limit"] = entry["env_steps_per_s"] / limit
        results["envs"][env_id] = entry
        print(
            env_id,
            json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in entry.items()}),
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    results["provenance"] = provenance()
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
