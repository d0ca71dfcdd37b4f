"""Planning from pixels on the image pointmass (paper Section 5.2, Figure 2): PTP against
planning without projection, graph search, MF TDM and TD3+HER, all on VAE latents, on the
image test task, against env steps.

Every learner sees latents (``VecLatentGoalWrapper``); the reward is the true-state
distance (``--latent-reward state``, Eq. 2), the latent distance (``latent``, Eq. 4) or the
distance in the base space of a flow fit on the latents of ``--flow-states`` other valid
states (``flow``; the flow is saved beside the VAE as ``<vae>_flow`` and read from there
after).
The VAE is read from ``--vae`` (a path given to ``ConvVAE.save``), or, when it is not
there, trained first on ``--samples`` new image triples with ``--dynamics-weight`` (Eq. 5)
and saved there, so the grid's cells with and without the dynamics term are two VAEs.
Success is the env's true-state threshold. The rest (checkpoints, ``--save-dir``,
``--resume``) is ``pointmass_learning.py``'s.

    .venv/bin/python benchmarks/ptp_learning.py --vae outputs/ptp13/vae_dyn1 \\
        --latent-reward state --reward-type sparse --learners tdm_short --steps 25000 50000 \\
        --seeds 0 --episodes 20 --save-dir outputs/ptp13 \\
        --out benchmarks/results/ptp_state_dyn1.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
from evaluate_checkpoints import main as evaluate_checkpoints
from latent_step_counts import latent_flow
from pointmass_learning import (
    EVALUATIONS,
    LEARNERS,
    SHORT_TAU,
    Evaluation,
    Learner,
    Suite,
    main,
)
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

import gym_ptp  # noqa: F401  (registers the ids)
from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.common.baselines import make_td3_her
from sb3_ptp.common.evaluation import evaluate_goal_policy
from sb3_ptp.planning import (
    GraphPlanner,
    GraphStart,
    PriorStart,
    SeenStart,
    SubgoalDensity,
    TDMValue,
    calibrated_tolerances,
    replay_buffer_states,
)
from sb3_ptp.planning.values import UNCALIBRATED_TOLERANCES
from sb3_ptp.vae import (
    ConvVAE,
    VAEConfig,
    collect_dataset,
    latent_planner_kwargs,
    latent_space,
    train_vae,
)
from sb3_ptp.vae.wrapper import VecLatentGoalWrapper

TRAIN_ID = "ptp/PointmassUWall-Image-v0"
TEST_ID = "ptp/PointmassUWall-Image-Test-v0"


def trained_vae(path: Path, samples: int, epochs: int, dynamics_weight: float) -> ConvVAE:
    """The VAE saved at ``path``, or a new one trained on ``samples`` fresh triples."""
    if path.with_suffix(".pt").exists():
        return ConvVAE.load(path)
    env = gym.make(TRAIN_ID)
    dataset = collect_dataset(env, samples, seed=0)
    env.close()
    vae = ConvVAE(VAEConfig(action_dim=dataset.action_dim, dynamics_weight=dynamics_weight))
    train_vae(vae, dataset, epochs=epochs, tensorboard_log=path.parent / "tensorboard")
    vae.save(path)
    return vae


#: what a latent run's JSON must agree on to be resumed or evaluated again
CHECKED = ("vae_sha256", "latent_reward", "reward_flow_sha256")


def reward_flow_path(vae_path: Path) -> Path:
    """Where the flow reward's density is saved: beside the VAE."""
    return vae_path.with_name(vae_path.name + "_flow")


def reward_flow(vae_path: Path, vae: ConvVAE, n_states: int) -> SubgoalDensity:
    """The flow reward's density: read from beside the VAE, or fit there first on the
    latents of ``n_states`` valid states of the training env (seed 1, not the VAE's data)."""
    path = reward_flow_path(vae_path)
    if path.with_suffix(".pt").exists():
        return SubgoalDensity.load(path)
    density, _ = latent_flow(vae, TRAIN_ID, n_states, max_steps=10_000, seed=0)
    density.save(path)
    return density


def vae_settings(path: Path, reward: str) -> dict[str, Any]:
    """What a run's JSON records of its latents: the VAE (path, config, a hash of its
    weights), the reward and the flow reward's density (a hash of its weights), so that a
    checkpoint is never scored on another VAE's latents by mistake."""
    weights = path.with_suffix(".pt")
    settings = {
        "vae": str(path),
        "vae_sha256": hashlib.sha256(weights.read_bytes()).hexdigest(),
        "vae_config": json.loads(path.with_suffix(".json").read_text()),
        "latent_reward": reward,
    }
    if reward == "flow":
        flow_weights = reward_flow_path(path).with_suffix(".pt")
        settings["reward_flow_sha256"] = hashlib.sha256(flow_weights.read_bytes()).hexdigest()
    return settings


def latent_suite(vae: ConvVAE, reward: str, density: SubgoalDensity | None = None) -> Suite:
    """Learners and evaluations on the latents of ``vae``."""

    def planned(model: BaseAlgorithm, env: VecEnv, n: int, seed: int, **parts: Any) -> dict:
        """The planner's scores, with its mean milliseconds a plan (the cost of a sub-goal
        space: projection, a flow)."""
        planner = PlanningWrapper(model, seed=seed, **parts)
        scores = evaluate_goal_policy(planner, env, n, seed=seed)
        return {**scores, "plan_ms": planner.stats.ms_per_plan}

    def with_tolerances(calibrated: bool) -> Callable[..., dict]:
        """:func:`planned` with a TDM's step-count tolerances scaled to its own error floor
        on the replay buffer's latents (``calibrated_tolerances``), or fixed at the state
        pointmass's (0.2, 1.0); other models plan with their default value."""

        def evaluate(model: BaseAlgorithm, env: VecEnv, n: int, seed: int, **parts: Any) -> dict:
            if isinstance(model, TDM):
                if calibrated:
                    tolerance, reach = calibrated_tolerances(model, replay_buffer_states(model))
                else:
                    tolerance, reach = UNCALIBRATED_TOLERANCES
                parts["value"] = TDMValue(model, tolerance=tolerance, reach=reach)
            return planned(model, env, n, seed, **parts)

        return evaluate

    def step_cem(
        start: type[PriorStart] = PriorStart,
        projected: bool = True,
        calibrated: bool = True,
        density: str | None = None,
    ) -> Evaluation:
        """CEM by step counts over the latents, its first population from ``start`` (with
        the VAE's prior); ``projected=False`` is the paper's ablation (no projection, no
        sub-goal check); ``density="fit"`` searches a flow of the replay buffer's latents
        instead; ``calibrated``: see :func:`with_tolerances`."""
        evaluate = with_tolerances(calibrated)
        return lambda model, env, n, seed: evaluate(
            model, env, n, seed, **latent_planner_kwargs(vae, "cem", start, projected, density)
        )

    def graph(calibrated: bool) -> Evaluation:
        """Shortest paths over the replay buffer's latents, nodes projected."""
        evaluate = with_tolerances(calibrated)
        return lambda model, env, n, seed: evaluate(
            model, env, n, seed, planner=GraphPlanner(), space=latent_space(vae)
        )

    # PTP by value (Eq. 3, K = 4 segments of T = 25 steps, the CEM budget of the
    # pointmass_fig2 experiment): the planner for learners without step counts (TD3 + HER)
    ptp_value = {
        "name": "paper",
        "n_segments": 4,
        "segment_steps": SHORT_TAU,
        "cem_kwargs": {"population_size": 200, "n_iterations": 8},
    }
    evaluations = {
        # the model-free evaluations of the state benchmark, unchanged on latents
        **{name: EVALUATIONS[name] for name in ("mf_tdm_short", "mf_tdm_long", "td3_her")},
        "ptp_value": lambda model, env, n, seed: planned(
            model, env, n, seed, **latent_planner_kwargs(vae, ptp_value)
        ),
        # the step planner from the latent prior, every candidate projected (PTP) or not
        "ptp": step_cem(calibrated=False),
        # the paper's ablation: no projection and no check of the sub-goals at all
        "no_projection": step_cem(projected=False, calibrated=False),
        "graph": graph(calibrated=False),
        "graph_calibrated": graph(calibrated=True),
        "ptp_calibrated": step_cem(),
        # the paper's ablation with the calibrated tolerances of the PTP cells it is set against
        "no_projection_calibrated": step_cem(projected=False),
        # PTP with CEM's first sub-goals drawn from the replay buffer's latents
        "ptp_seen": step_cem(SeenStart, calibrated=False),
        "ptp_seen_calibrated": step_cem(SeenStart),
        # PTP with CEM started from the shortest path over the replay buffer's latents
        "ptp_graph_calibrated": step_cem(GraphStart),
        # the same without projection (the paper's ablation on the start that works)
        "graph_start_no_projection_calibrated": step_cem(GraphStart, projected=False),
        # CEM from a flow of the replay buffer's latents in place of prior and projection
        "ptp_flow_calibrated": step_cem(density="fit"),
    }
    planners = ("ptp", "no_projection", "graph")
    learners = {
        "tdm_short": Learner(
            lambda env, seed: TDM("MultiInputPolicy", env, max_tau=SHORT_TAU, seed=seed),
            (
                "mf_tdm_short",
                *planners,
                "graph_calibrated",
                "ptp_calibrated",
                "no_projection_calibrated",
                "ptp_seen",
                "ptp_seen_calibrated",
                "ptp_graph_calibrated",
                "graph_start_no_projection_calibrated",
                "ptp_flow_calibrated",
            ),
        ),
        # one scalar reward per transition (Eq. 4 or Eq. 2 as a distance, not per dimension)
        "tdm_short_scalar": Learner(
            lambda env, seed: TDM(
                "MultiInputPolicy", env, max_tau=SHORT_TAU, vectorized=False, seed=seed
            ),
            ("mf_tdm_short", *planners, "graph_calibrated", "ptp_graph_calibrated"),
        ),
        "tdm_long": LEARNERS["tdm_long"],
        # dense reward: no step counts to plan by, so the value planner only
        "td3_her": Learner(
            lambda env, seed: make_td3_her(env, seed=seed), ("td3_her", "ptp_value")
        ),
    }
    return Suite(
        TRAIN_ID,
        TEST_ID,
        learners,
        evaluations,
        wrap=lambda venv: VecLatentGoalWrapper(venv, vae, reward=reward, density=density),
    )


def run() -> None:
    parser = argparse.ArgumentParser(
        description="The VAE's options; every other option is pointmass_learning.py's "
        "(--steps, --seeds, --learners, --evaluations, --episodes, --save-dir, --resume, ...)"
    )
    parser.add_argument("--vae", required=True, help="VAE path (trained there if missing)")
    parser.add_argument("--latent-reward", default="state", choices=["state", "latent", "flow"])
    parser.add_argument(
        "--flow-states", type=int, default=20_000, help="states the flow reward is fit on"
    )
    parser.add_argument("--samples", type=int, default=10_000, help="VAE data (if trained)")
    parser.add_argument("--vae-epochs", type=int, default=15)
    parser.add_argument("--dynamics-weight", type=float, default=1.0)
    parser.add_argument(
        "--reevaluate",
        action="store_true",
        help="evaluate saved checkpoints again instead (evaluate_checkpoints.py's options)",
    )
    known, rest = parser.parse_known_args()
    path = Path(known.vae)
    if known.reevaluate and not path.with_suffix(".pt").exists():
        parser.error(f"--reevaluate needs the VAE the runs were trained on: no {path}.pt")
    vae = trained_vae(path, known.samples, known.vae_epochs, known.dynamics_weight)
    density = None
    if known.latent_reward == "flow":
        density = reward_flow(path, vae, known.flow_states)
    suite = latent_suite(vae, known.latent_reward, density)
    settings = vae_settings(path, known.latent_reward)
    if known.reevaluate:
        evaluate_checkpoints({"latent": suite}, argv=rest, settings=settings, checked=CHECKED)
    else:
        main(
            suite,
            "ptp_learning.json",
            argv=rest,
            description=__doc__.splitlines()[0],
            settings=settings,
            checked=CHECKED,
        )


if __name__ == "__main__":
    run()
