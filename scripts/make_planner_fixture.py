"""Make the planner regression fixture: a small TDM trained on the pointmass, and a sample
of its replay buffer's states and moves (tests/test_planner_regression.py).

    .venv/bin/python scripts/make_planner_fixture.py [--steps 40000] [--net 128]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env

import gym_ptp  # noqa: F401  (registers the envs)
from sb3_ptp import TDM
from sb3_ptp.planning.space import replay_buffer_states

TRAIN_ID = "ptp/PointmassUWall-v0"
#: seen states kept with the model (the planner's graph nodes, seen-state check and moves)
SEEN_STATES = 3000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40_000)
    parser.add_argument("--net", type=int, default=128, help="units of each of 2 layers")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="tests/fixtures")
    args = parser.parse_args()
    th.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = make_vec_env(TRAIN_ID, n_envs=1, seed=args.seed)
    model = TDM(
        "MultiInputPolicy",
        env,
        max_tau=25,
        policy_kwargs=dict(net_arch=[args.net, args.net]),
        seed=args.seed,
    )
    model.learn(args.steps)
    model.save(out / "planner_tdm", exclude=["replay_buffer"])
    seen = replay_buffer_states(model)
    rows = np.random.default_rng(args.seed).choice(len(seen["achieved_goal"]), SEEN_STATES, False)
    np.savez_compressed(out / "planner_tdm_seen.npz", **{k: v[rows] for k, v in seen.items()})


if __name__ == "__main__":
    main()
