"""Where a latent planner's sub-goals lie: every plan of a few image test episodes, each
sub-goal placed at the valid position whose rendered frame's latent is nearest, with that
latent distance (how far the sub-goal is off the images' manifold).

The frames of a 0.125-spaced grid of valid positions stand for the manifold
(``vae_projection.py``); neighbouring frames lie about 0.35 apart in latent units, so a
sub-goal much farther than that from every frame is no image the env can show, and the
latent TDM's value there is untested. Prints one line per plan and writes JSON.

    .venv/bin/python benchmarks/ptp_trace.py --vae outputs/ptp17/vae \\
        --model outputs/ptp17/tdm_short_seed0_50000.zip --episodes 3 \\
        --planner-kwargs '{"cem": {"start": "seen"}, "space": {"keep_near_seen": true}}' \\
        --out benchmarks/results/ptp_trace.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from planner_parts import check_parts, planner_parts
from pointmass_learning import load_saved_buffer, make_envs
from ptp_learning import latent_suite
from vae_projection import manifold_latents, nearest

from sb3_ptp import PlanningWrapper
from sb3_ptp.common.provenance import provenance
from sb3_ptp.planning import PRESETS, calibrated_tolerances, replay_buffer_states
from sb3_ptp.planning.values import UNCALIBRATED_TOLERANCES
from sb3_ptp.vae import ConvVAE


def placed(points: np.ndarray, grid: np.ndarray, grid_latents: np.ndarray) -> list[dict]:
    """Each latent ``points[i]`` as the position of its nearest frame and the distance."""
    distances, index = nearest(np.atleast_2d(points), grid_latents)
    return [
        {"position": [round(float(v), 2) for v in grid[i]], "latent_distance": round(float(d), 3)}
        for i, d in zip(index, distances, strict=True)
    ]


def with_latent_prior(options: dict[str, Any], preset: str, vae: ConvVAE) -> dict[str, Any]:
    """``options`` with a CEM planner's start centred on the VAE's latent prior, unless
    the start's ``mean`` and ``std`` are given (the graph planner has no start)."""
    if preset == "graph":
        return options
    arguments = dict(options.get(preset) or {})
    start = arguments.get("start", "prior")
    start = {"name": start} if isinstance(start, str) else dict(start)
    start.setdefault("mean", vae.prior_mean)
    start.setdefault("std", vae.prior_std)
    return {**options, preset: {**arguments, "start": start}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vae", required=True, help="path given to ConvVAE.save")
    parser.add_argument("--model", required=True, help="latent TDM (its replay buffer beside)")
    parser.add_argument("--latent-reward", default="state", choices=["state", "latent"])
    parser.add_argument("--reward-type", default="sparse", choices=["dense", "sparse"])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--uncalibrated-tolerances",
        action="store_true",
        help=f"the TDM's tolerances fixed at {UNCALIBRATED_TOLERANCES} (the state pointmass's) "
        "instead of calibrated_tolerances on its replay buffer",
    )
    parser.add_argument(
        "--planner",
        default="cem",
        choices=list(PRESETS),
        help="the planner preset (cem: CEM by step counts, graph: graph search, paper: Eq. 3)",
    )
    parser.add_argument(
        "--planner-kwargs",
        default="{}",
        help="JSON arguments of the PlanningWrapper's parts (planner_parts.py; every "
        "candidate is projected, and CEM starts from the VAE's prior, unless given)",
    )
    parser.add_argument("--out", default="benchmarks/results/ptp_trace.json")
    args = parser.parse_args()
    options = json.loads(args.planner_kwargs)
    try:
        check_parts(options)
    except ValueError as error:
        parser.error(str(error))
    th.set_num_threads(1)
    vae = ConvVAE.load(Path(args.vae))
    grid, grid_latents = manifold_latents(vae, 0.125)
    suite = latent_suite(vae, args.latent_reward)
    env, eval_env = make_envs(suite, args.seed, {"reward_type": args.reward_type})
    model = suite.learners["tdm_short"].build(env, args.seed)
    model.set_parameters(args.model, exact_match=True)
    buffer = Path(args.model.removesuffix(".zip") + "_buffer.pkl")  # pointmass_learning's name
    load_saved_buffer(model, env, buffer)
    if args.uncalibrated_tolerances:
        tolerance, reach = UNCALIBRATED_TOLERANCES
    else:
        tolerance, reach = calibrated_tolerances(model, replay_buffer_states(model))
    options["value"] = {"tolerance": tolerance, "reach": reach, **(options.get("value") or {})}
    options = with_latent_prior(options, args.planner, vae)
    parts = planner_parts(model, options, args.planner, project=vae.project)
    planner = PlanningWrapper(model, seed=10_000 + args.seed, **parts)
    eval_env.seed(10_000 + args.seed)
    observation = eval_env.reset()
    episodes = []
    for episode in range(args.episodes):
        done, steps = False, 0
        while not done:
            action, _ = planner.predict(observation, deterministic=True)
            observation, _, dones, infos = eval_env.step(action)
            done, steps = bool(dones[0]), steps + 1
        plans = [
            {
                "step": plan.step,
                "start": placed(plan.start, grid, grid_latents)[0],
                "subgoals": placed(plan.subgoals, grid, grid_latents) if len(plan.subgoals) else [],
                "segment_steps": None
                if plan.segment_steps is None  # the paper's planner counts no steps
                else [round(float(s), 1) for s in plan.segment_steps],
                "reason": plan.reason,
            }
            for plan in planner.episode_plans[0]
        ]
        success = bool(infos[0].get("is_success", False))
        episodes.append({"success": success, "steps": steps, "plans": plans})
        print(f"episode {episode}: success {success}, {steps} steps")
        for plan in plans:
            where = [f"{s['position']}|{s['latent_distance']}" for s in plan["subgoals"]]
            print(f"  step {plan['step']} at {plan['start']['position']}: {where} {plan['reason']}")
    distances = [s["latent_distance"] for e in episodes for p in e["plans"] for s in p["subgoals"]]
    summary = {
        "success_rate": float(np.mean([e["success"] for e in episodes])),
        "subgoals": len(distances),
        "subgoal_latent_distance_median": float(np.median(distances)) if distances else None,
        "subgoals_beyond_0.5": float(np.mean(np.array(distances) > 0.5)) if distances else None,
    }
    print(json.dumps(summary))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "settings": vars(args),
                **summary,
                "episodes": episodes,
                "provenance": provenance(),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
