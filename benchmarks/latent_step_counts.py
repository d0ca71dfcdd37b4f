"""How well latent TDMs' step counts and the latent distance track the true shortest path.

The planners (graph search, PTP) read from a vectorized TDM the steps it needs between
two states (``TDMValue.steps``, with the tolerances calibrated to the TDM's error floor,
as the benchmarks plan). On random pairs of valid pointmass states, rendered and
encoded by the VAE, this compares those counts with the true fewest steps (the
geodesic distance round the U's walls over the largest step), for each TDM given, and
also compares the latent L1 distance (what Eq. 4's reward is made of) with the geodesic
and with the straight-line distance; with ``--flow-states``, also the L2 distance in the base
space of a flow (:class:`~sb3_ptp.planning.SubgoalDensity`) fit on the latents of that
many other valid states (issue 50: does the flow's base space rank pairs better than
the latents do?). It reports the rank correlations with the true
steps (of the counts, and of the value at the largest horizon, which no tolerance
touches), and for the pairs within one planning segment (true steps <= ``--segment``)
and beyond it, how many the TDM counts as within a segment. Prints and writes JSON.

    .venv/bin/python benchmarks/latent_step_counts.py --vae outputs/ptp26/vae_dyn1 \\
        --model latent_s0=outputs/ptp26/latent/tdm_short_seed0_100000.zip \\
        --model state_s0=outputs/ptp27/dyn1/tdm_short_seed0_100000.zip \\
        --out benchmarks/results/latent_step_counts.json
    .venv/bin/python benchmarks/latent_step_counts.py --vae outputs/ptp_flow/vae_dyn1 \\
        --flow-states 20000 --flow-steps 10000 --out benchmarks/results/flow_base_ranking.json
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

import gym_ptp  # noqa: F401  (registers the ids)
from gym_ptp.geometry import MAX_STEP, geodesic_distance
from sb3_ptp.common.provenance import provenance
from sb3_ptp.planning.density import FitReport, SubgoalDensity
from sb3_ptp.planning.values import TDMValue, calibrated_tolerances
from sb3_ptp.tdm import TDM
from sb3_ptp.vae import ConvVAE, collect_dataset

#: bins of the true fewest steps in the report
STEP_BINS = ((1, 5), (6, 12), (13, 25), (26, 50), (51, 1000))


def average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks of ``x`` from 0, tied values sharing the mean of their ranks."""
    ranks = np.empty(len(x))
    ranks[np.argsort(x, kind="stable")] = np.arange(len(x))
    _, inverse, counts = np.unique(x, return_inverse=True, return_counts=True)
    return (np.bincount(inverse, weights=ranks) / counts)[inverse]


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation, ties at their average rank (the true steps are whole
    numbers and many step counts sit at their floor of 1, so ties are common)."""
    return float(np.corrcoef(average_ranks(x), average_ranks(y))[0, 1])


def within_segment(counts: np.ndarray, true_steps: np.ndarray, segment: int) -> dict:
    """Share of the pairs counted as within ``segment`` steps, among those truly within it
    (recall) and among those truly beyond it (false reach)."""
    counted = counts <= segment
    near = true_steps <= segment
    return {
        "recall": float(counted[near].mean()) if near.any() else None,
        "false_reach": float(counted[~near].mean()) if (~near).any() else None,
        "pairs_within": int(near.sum()),
    }


def by_bin(values: np.ndarray, true_steps: np.ndarray) -> dict[str, float | None]:
    """Median of ``values`` per bin of the true steps."""
    medians: dict[str, float | None] = {}
    for low, high in STEP_BINS:
        rows = (true_steps >= low) & (true_steps <= high)
        medians[f"{low}-{high}"] = float(np.median(values[rows])) if rows.any() else None
    return medians


@dataclass(frozen=True)
class StatePairs:
    """Random pairs of rendered valid states: their images, true positions and steps."""

    images: np.ndarray  # (n_states, H, W, 3) uint8, the states' images
    first: np.ndarray  # (n_pairs,) index of each pair's start
    second: np.ndarray  # (n_pairs,) index of each pair's goal
    true_steps: np.ndarray  # (n_pairs,) fewest env steps round the walls
    straight: np.ndarray  # (n_pairs,) straight-line distance, walls ignored


def state_pairs(env_id: str, n_states: int, n_pairs: int, seed: int) -> StatePairs:
    """``n_states`` valid states of ``env_id`` (rendered as the VAE's data is) and up to
    ``n_pairs`` random pairs of distinct ones."""
    env = gym.make(env_id)
    samples = collect_dataset(env, n_states, seed=seed, progress_bar=False).samples
    env.close()
    positions = samples["state"].astype(np.float64)
    first, second = np.random.default_rng(seed).integers(0, n_states, size=(2, n_pairs))
    keep = first != second
    first, second = first[keep], second[keep]
    geodesic = geodesic_distance(positions[first], positions[second])
    return StatePairs(
        images=samples["image"],
        first=first,
        second=second,
        true_steps=np.ceil(geodesic / MAX_STEP - 1e-9),
        straight=np.linalg.norm(positions[first] - positions[second], axis=1),
    )


def pair_latent_l1(latents: np.ndarray, pairs: StatePairs) -> np.ndarray:
    """L1 distance between the latents of each pair's two states (Eq. 4's reward)."""
    return np.abs(latents[pairs.first] - latents[pairs.second]).sum(1)


def latent_distance_report(distances: np.ndarray, pairs: StatePairs) -> dict:
    """How a distance between each pair's two states (such as :func:`pair_latent_l1`)
    tracks their true steps."""
    return {
        "spearman_vs_true_steps": spearman(distances, pairs.true_steps),
        "spearman_vs_straight_line": spearman(distances, pairs.straight),
        "median_by_true_steps": by_bin(distances, pairs.true_steps),
    }


def latent_flow(
    vae: ConvVAE, env_id: str, n_states: int, max_steps: int, seed: int
) -> tuple[SubgoalDensity, FitReport]:
    """A flow fit (seed ``seed``) on the latents of ``n_states`` valid states of ``env_id``
    drawn with seed ``seed + 1`` (other states than those a VAE or a table was made of),
    and how its fit went."""
    env = gym.make(env_id)
    images = collect_dataset(env, n_states, seed=seed + 1, progress_bar=False).samples["image"]
    env.close()
    density = SubgoalDensity()
    fit = density.fit(vae.embed(images), max_steps=max_steps, seed=seed)
    return density, fit


def flow_base_report(
    vae: ConvVAE,
    latents: np.ndarray,
    pairs: StatePairs,
    env_id: str,
    n_states: int,
    max_steps: int,
    seed: int,
) -> dict:
    """A flow fit on the latents of ``n_states`` other valid states (seed ``seed + 1``),
    and how the L2 distance between the base points of each pair's two latents tracks
    their true steps."""
    density, fit = latent_flow(vae, env_id, n_states, max_steps, seed)
    base = density.to_base(latents)
    distances = np.linalg.norm(base[pairs.first] - base[pairs.second], axis=1)
    return {
        "fit_states": n_states,
        "fit_steps": fit.steps,
        "stopped_early": fit.stopped_early,
        "validation_log_prob": fit.validation_log_prob[-1],
        **latent_distance_report(distances, pairs),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vae", required=True, help="VAE path (ConvVAE.save)")
    parser.add_argument(
        "--model", action="append", default=[], help="NAME=path of a latent TDM (.zip)"
    )
    parser.add_argument("--env-id", default="ptp/PointmassUWall-Image-v0")
    parser.add_argument("--states", type=int, default=1500)
    parser.add_argument("--pairs", type=int, default=4000)
    parser.add_argument("--segment", type=int, default=25, help="steps of one planning segment")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument(
        "--flow-states", type=int, default=0, help="fit a flow on this many other states' latents"
    )
    parser.add_argument("--flow-steps", type=int, default=2000, help="the flow fit's step budget")
    parser.add_argument("--out", default="benchmarks/results/latent_step_counts.json")
    args = parser.parse_args()

    vae = ConvVAE.load(Path(args.vae))
    pairs = state_pairs(args.env_id, args.states, args.pairs, args.seed)
    latents = vae.embed(pairs.images)
    first, second, true_steps = pairs.first, pairs.second, pairs.true_steps
    latent_l1 = pair_latent_l1(latents, pairs)
    results: dict = {
        "settings": vars(args),
        "latent_l1": latent_distance_report(latent_l1, pairs),
        "models": {},
    }
    print(
        f"{len(first)} pairs; latent L1 vs true steps: rank corr "
        f"{results['latent_l1']['spearman_vs_true_steps']:.2f}, vs straight line "
        f"{results['latent_l1']['spearman_vs_straight_line']:.2f}"
    )
    if args.flow_states:
        results["flow_base_l2"] = flow_base_report(
            vae, latents, pairs, args.env_id, args.flow_states, args.flow_steps, args.seed
        )
        print(
            f"flow base-space L2 vs true steps: rank corr "
            f"{results['flow_base_l2']['spearman_vs_true_steps']:.2f}, vs straight line "
            f"{results['flow_base_l2']['spearman_vs_straight_line']:.2f}"
        )
    for spec in args.model:
        name, _, path = spec.partition("=")
        model = TDM.load(path, device="cpu")
        tolerance, reach = calibrated_tolerances(
            model, {"observation": latents, "achieved_goal": latents}
        )
        value = TDMValue(model, tolerance=tolerance, reach=reach)
        counts = value.steps(latents[first], latents[first], latents[second])
        # the value at the largest horizon, free of any tolerance: minus the distance the
        # TDM expects to leave
        left = -value.values(latents[first], latents[first], latents[second], value.max_horizon)
        results["models"][name] = {
            "path": path,
            "tolerance": tolerance,
            "reach": reach,
            "spearman_vs_true_steps": spearman(counts, true_steps),
            "value_spearman_vs_true_steps": spearman(left, true_steps),
            "value_spearman_vs_latent_l1": spearman(left, latent_l1),
            "median_value_left_by_true_steps": by_bin(left, true_steps),
            **within_segment(counts, true_steps, args.segment),
            "median_count_by_true_steps": by_bin(counts, true_steps),
        }
        row = results["models"][name]
        print(
            f"{name}: floor-calibrated tolerance {tolerance:.3f}, reach {reach:.3f}; rank corr "
            f"{row['spearman_vs_true_steps']:.2f} (its value at the largest horizon: "
            f"{row['value_spearman_vs_true_steps']:.2f}; with the latent L1: "
            f"{row['value_spearman_vs_latent_l1']:.2f}); within {args.segment} steps: recall "
            f"{row['recall']:.2f}, false reach {row['false_reach']:.2f}; median counts "
            f"{row['median_count_by_true_steps']}"
        )
    results["provenance"] = provenance()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
