"""Milliseconds per replanning of ``PlanningWrapper`` against the bare network floor.

A TDM with [400, 300] actor and twin critics (untrained: timing does not depend on the
weights) on ``ptp/PointmassUWall-Test-v0``; the planner at its defaults (K = 4, so 3
sub-goals, population 1000, 15 iterations). The floor is the same networks' forward
passes (actor, then both critics) on the same number of rows, 1000 candidates x 4
segments per iteration, 15 iterations, from inputs built beforehand. The two are
measured alternately in one process, so load from other processes hits both alike.
Prints a table and writes JSON.

    .venv/bin/python benchmarks/planning_latency.py --repeats 7 --threads 2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch as th

import gym_ptp  # noqa: F401  (registers the ids)
from sb3_ptp.common.provenance import provenance
from sb3_ptp.planning import PaperCEM, PlanningWrapper, TDMValue
from sb3_ptp.planning.values import UNCALIBRATED_TOLERANCES
from sb3_ptp.tdm import TDM

ENV_ID = "ptp/PointmassUWall-Test-v0"


def network_floor(model: TDM, rows: int, n_iterations: int, tau: int) -> float:
    """Seconds of ``n_iterations`` bare forward passes of actor and twin critics on
    ``rows`` prepared inputs (the compute the planner cannot avoid)."""
    policy = model.policy
    obs_dim = policy.observation_space["observation"].shape[0]
    goal_dim = policy.observation_space["desired_goal"].shape[0]
    inputs = [th.randn(rows, obs_dim + goal_dim + 1) for _ in range(n_iterations)]
    for features in inputs:
        features[:, -1] = tau / policy.max_tau
    start = time.perf_counter()
    with th.inference_mode():
        for features in inputs:
            policy.critic.from_features(features, policy.actor.from_features(features))
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed replannings")
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    parser.add_argument("--population", type=int, default=1000)
    parser.add_argument("--iterations", type=int, default=15)
    parser.add_argument("--segments", type=int, default=4, help="K (K - 1 sub-goals)")
    parser.add_argument("--out", default="benchmarks/results/planning_latency.json")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    env = gym.make(ENV_ID)
    model = TDM("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[400, 300]), seed=0)
    paper = PaperCEM(
        n_segments=args.segments,
        cem_kwargs=dict(population_size=args.population, n_iterations=args.iterations),
    )
    # the wrapper binds the planner to the model's value (Eq. 3 counts no steps: the
    # tolerances are given only so that the untrained model needs no replay buffer to
    # calibrate them on); the planner's plans are then timed alone
    tolerance, reach = UNCALIBRATED_TOLERANCES
    PlanningWrapper(
        model, planner=paper, value=TDMValue(model, tolerance=tolerance, reach=reach), seed=0
    )
    obs, _ = env.reset(seed=0)
    rows = args.population * args.segments
    tau = paper.segment_steps - 1
    load_before = os.getloadavg()
    paper.plan(obs, None, 0, None)  # warm-up: K - 1 sub-goals, no warm start
    network_floor(model, rows, args.iterations, tau)
    plan_s, floor_s = [], []
    for _ in range(args.repeats):
        plan_s.append(paper.plan(obs, None, 0, None).seconds)
        floor_s.append(network_floor(model, rows, args.iterations, tau))
        print(
            f"replanning {1e3 * plan_s[-1]:7.1f} ms   network floor {1e3 * floor_s[-1]:7.1f} ms",
            flush=True,
        )
    plan_ms, floor_ms = 1e3 * float(np.median(plan_s)), 1e3 * float(np.median(floor_s))
    ratio = float(np.median(np.array(plan_s) / np.array(floor_s)))
    print(
        f"median: replanning {plan_ms:.1f} ms, floor {floor_ms:.1f} ms, "
        f"ratio {ratio:.2f}x (target <= 1.2x); load average {load_before} -> {os.getloadavg()}"
    )
    result = dict(
        env_id=ENV_ID,
        settings=vars(args),
        value_function="untrained sb3_ptp.TDM, actor and twin critics [400, 300]",
        rows_per_iteration=rows,
        replanning_ms=[1e3 * s for s in plan_s],
        floor_ms=[1e3 * s for s in floor_s],
        median_replanning_ms=plan_ms,
        median_floor_ms=floor_ms,
        median_ratio=ratio,
        target_ratio=1.2,
        load_average_before=load_before,
        load_average_after=os.getloadavg(),
        torch_threads=th.get_num_threads(),
        cpu_count=os.cpu_count(),
        torch=th.__version__,
        stable_baselines3=stable_baselines3.__version__,
        python=platform.python_version(),
        machine=platform.machine(),
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    result["provenance"] = provenance()
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
