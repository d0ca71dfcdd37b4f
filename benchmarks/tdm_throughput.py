"""Env+gradient steps per second of TDM against SB3's TD3 + HerReplayBuffer, in one process.

All learn on ``ptp/PointmassUWall-v0`` with [400, 300] networks (``--net-arch``), batch
128, one gradient step per env step and the same number of envs: TDM on its
explicit-gradient fast path, the same TDM through autograd (``policy.explicit_gradients =
False``, the path of any other activation or features extractor) and TD3+HER. After the
random warm-up, the methods take turns learning ``--steps`` env steps for ``--rounds``
rounds, so that load from other processes hits them alike. The speedup reported is the
median over rounds of each round's ratio (the rates of one round are measured seconds
apart). Prints a table and writes JSON.

    .venv/bin/python benchmarks/tdm_throughput.py --steps 500 --rounds 10 --n-envs 1
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env

import gym_ptp  # noqa: F401  (registers the ids)
from sb3_ptp.common.baselines import make_td3_her
from sb3_ptp.common.provenance import provenance
from sb3_ptp.tdm import TDM

ENV_ID = "ptp/PointmassUWall-v0"


def autograd_tdm(model: TDM) -> TDM:
    """``model`` switched to its autograd path."""
    model.policy.explicit_gradients = False
    return model


def builders(
    buffer_size: int, n_envs: int, threads: int | None, net_arch: list[int]
) -> dict[str, Callable[[int], BaseAlgorithm]]:
    """Method name -> ``seed -> model``, all with the same networks, batch and UTD ratio
    (``gradient_steps=-1``: one gradient step per env step, whatever the number of envs)."""
    common = dict(buffer_size=buffer_size, batch_size=128, learning_starts=1000, gradient_steps=-1)
    arch = dict(net_arch=list(net_arch))

    def env(n: int) -> gym.Env:
        return make_vec_env(ENV_ID, n_envs=n)

    def tdm(seed: int) -> TDM:
        return TDM(
            "MultiInputPolicy",
            env(n_envs),
            max_tau=25,
            policy_kwargs=dict(arch),
            seed=seed,
            n_threads=threads,
            **common,
        )

    return {
        "TDM": tdm,
        "TDM (autograd)": lambda seed: autograd_tdm(tdm(seed)),
        "TD3+HER": lambda seed: make_td3_her(
            env(n_envs), policy_kwargs=dict(arch), seed=seed, **common
        ),
    }


def measure(model: BaseAlgorithm, steps: int) -> float:
    """Steps/s of ``learn`` over ``steps`` more env steps (counted: with several envs
    ``learn`` may overshoot to a multiple of their number)."""
    before, start = model.num_timesteps, time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return (model.num_timesteps - before) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500, help="env steps per method and round")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch threads of TDM (its n_threads; default: TDM's default, torch's setting)",
    )
    parser.add_argument(
        "--td3-threads",
        type=int,
        default=-1,
        help="torch threads of the process, used by TD3+HER and by TDM without --threads "
        "(default -1: leave torch's setting)",
    )
    parser.add_argument(
        "--td3-flush-denormal",
        action="store_true",
        help="give TD3+HER TDM's flush-denormal setting too (torch.set_flush_denormal)",
    )
    parser.add_argument("--buffer-size", type=int, default=1_000_000)
    parser.add_argument("--n-envs", type=int, default=1, help="envs of every method's VecEnv")
    parser.add_argument(
        "--net-arch",
        type=int,
        nargs="+",
        default=[400, 300],
        help="hidden layers of every network (tiny ones, e.g. 4 4, leave what is not "
        "matrix products: each method's Python, buffer and optimizer floor)",
    )
    parser.add_argument("--out", default="benchmarks/results/tdm_throughput.json")
    args = parser.parse_args()
    args.td3_threads = None if args.td3_threads == -1 else args.td3_threads
    if args.td3_threads is not None:
        th.set_num_threads(args.td3_threads)
    models = {
        name: build(0)
        for name, build in builders(
            args.buffer_size, args.n_envs, args.threads, args.net_arch
        ).items()
    }
    for name, model in models.items():
        th.set_flush_denormal(args.td3_flush_denormal and not name.startswith("TDM"))
        model.learn(model.learning_starts + 200)  # warm-up: random steps, then some updates
    rates: dict[str, list[float]] = {name: [] for name in models}
    for round_index in range(args.rounds):
        for name, model in models.items():
            if not name.startswith("TDM"):  # TDM.learn sets its flag and restores it after
                th.set_flush_denormal(args.td3_flush_denormal)
            rates[name].append(measure(model, args.steps))
        print(f"round {round_index}: " + ", ".join(f"{n} {r[-1]:.1f}" for n, r in rates.items()))
    summary = {name: float(np.median(values)) for name, values in rates.items()}
    # each round's ratio pairs runs made seconds apart, so a change of the machine's speed
    # during the run (other tenants) cancels in it; a ratio of medians would mix them
    ratios = {
        name: np.asarray(rates[name]) / np.asarray(rates["TD3+HER"])
        for name in ("TDM", "TDM (autograd)")
    }
    speedup = float(np.median(ratios["TDM"]))
    autograd_speedup = float(np.median(ratios["TDM (autograd)"]))
    print(
        f"median steps/s: {summary}; median of the rounds' ratios: TDM / TD3+HER = "
        f"{speedup:.2f}x (rounds {ratios['TDM'].min():.2f}-{ratios['TDM'].max():.2f}), "
        f"TDM (autograd) / TD3+HER = {autograd_speedup:.2f}x"
    )
    result = dict(
        env_id=ENV_ID,
        settings=vars(args),
        steps_per_s=rates,
        median_steps_per_s=summary,
        speedup=speedup,
        autograd_speedup=autograd_speedup,
        round_speedups={name: values.tolist() for name, values in ratios.items()},
        speedup_of_medians=summary["TDM"] / summary["TD3+HER"],
        torch=th.__version__,
        sb3=stable_baselines3.__version__,
        machine=platform.processor() or platform.machine(),
        td3_her_torch_threads=th.get_num_threads(),
    )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    result["provenance"] = provenance()
    Path(args.out).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
