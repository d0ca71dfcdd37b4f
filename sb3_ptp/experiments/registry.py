"""The names an experiment may use: methods (how to build, load and check a learner),
evaluations (how a saved model is run on the test task) and envs (their test task, validity
check, oracle and whether they observe images). Every name in a YAML file is checked
against these tables."""

from __future__ import annotations

import copy
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.vec_env import VecEnv

import gym_ptp  # noqa: F401  (registers the ids)
from gym_ptp import geometry
from sb3_ptp import TDM, PlanningWrapper
from sb3_ptp.common.baselines import make_sac_her, make_td3_her
from sb3_ptp.experiments.metrics import pointmass_oracle_steps
from sb3_ptp.experiments.mpc_learner import MPCLearner
from sb3_ptp.planning import (
    GraphStart,
    SubgoalSpace,
    TDMValue,
    calibrated_tolerances,
    replay_buffer_states,
)
from sb3_ptp.vae import ConvVAE, latent_planner_kwargs, latent_space

#: Constructor arguments the runner sets itself (a YAML file may not).
RUNNER_ARGUMENTS = frozenset({"self", "policy", "env", "seed", "tensorboard_log"})


@dataclass(frozen=True)
class Method:
    """How to build and reload one kind of learner.

    :param build: ``build(env, seed, tensorboard_log, **hyperparams)``
    :param load: ``load(path, env, tensorboard_log)`` of a saved model
    :param signatures: the callables whose keyword arguments the hyperparameters may be
        (``build`` forwards them there)
    :param fixed: arguments ``build`` sets, which the hyperparameters may not
    :param model_file: file name of a saved model
    :param buffer_suffix: file suffix of a saved replay buffer
    """

    build: Callable[..., Any]
    load: Callable[[str, VecEnv, str], Any]
    signatures: tuple[Callable[..., Any], ...]
    fixed: frozenset[str] = frozenset()
    model_file: str = "model.zip"
    buffer_suffix: str = ".pkl"

    def new(self, env: VecEnv, seed: int, tensorboard_log: str | None, **hyperparams: Any) -> Any:
        """A fresh learner, built from a deep copy of ``hyperparams`` (SB3 writes into a
        given ``policy_kwargs``, which runs and YAML aliases may share)."""
        return self.build(env, seed, tensorboard_log, **copy.deepcopy(hyperparams))

    def accepted(self) -> set[str]:
        """The hyperparameter names the method takes."""
        names: set[str] = set()
        for function in self.signatures:
            names |= {
                name
                for name, parameter in inspect.signature(function).parameters.items()
                if parameter.kind not in (parameter.VAR_KEYWORD, parameter.VAR_POSITIONAL)
            }
        return names - RUNNER_ARGUMENTS - self.fixed - {"_init_setup_model"}


def _sb3_load(cls: type) -> Callable[[str, VecEnv, str], Any]:
    return lambda path, env, log: cls.load(path, env=env, tensorboard_log=log)


METHODS: dict[str, Method] = {
    "tdm": Method(
        build=lambda env, seed, log, **kw: TDM(
            "MultiInputPolicy", env, seed=seed, tensorboard_log=log, **kw
        ),
        load=_sb3_load(TDM),
        signatures=(TDM.__init__,),
    ),
    "td3_her": Method(
        build=lambda env, seed, log, **kw: make_td3_her(env, seed=seed, tensorboard_log=log, **kw),
        load=_sb3_load(TD3),
        signatures=(make_td3_her, TD3.__init__),
        fixed=frozenset({"replay_buffer_class"}),
    ),
    "sac_her": Method(
        build=lambda env, seed, log, **kw: make_sac_her(env, seed=seed, tensorboard_log=log, **kw),
        load=_sb3_load(SAC),
        signatures=(make_sac_her, SAC.__init__),
        fixed=frozenset({"replay_buffer_class"}),
    ),
    "mpc": Method(
        build=lambda env, seed, log, **kw: MPCLearner(env, seed=seed, **kw),
        load=lambda path, env, log: MPCLearner.load(path, env),
        signatures=(MPCLearner.__init__,),
        model_file="model.pt",
        buffer_suffix=".npz",
    ),
}


@dataclass(frozen=True)
class EnvSuite:
    """A training env id and what evaluating on its test task needs.

    :param test_id: the test task's env id
    :param distance_key: ``info`` entry whose final value is the episode's final distance
    :param is_valid: the state-validity check of the planners' ``_valid`` evaluations
    :param oracle_steps: ``oracle_steps(start, goal)``, the fewest steps to success
    :param images: the observations are images: runs see them through the experiment's
        VAE, and the oracle gets the true states of the env's ``info``
    """

    test_id: str
    distance_key: str
    is_valid: Callable[[np.ndarray], np.ndarray] | None = None
    oracle_steps: Callable[[np.ndarray, np.ndarray], int] | None = None
    images: bool = False


ENVS: dict[str, EnvSuite] = {
    "ptp/PointmassUWall-v0": EnvSuite(
        "ptp/PointmassUWall-Test-v0", "distance", geometry.is_valid_state, pointmass_oracle_steps
    ),
    "ptp/SawyerPushAndReach-v0": EnvSuite(
        "ptp/SawyerPushAndReach-Test-v0", "hand_and_puck_distance"
    ),
    # Latent planning has no validity check: its sub-goals are latents, not positions.
    "ptp/PointmassUWall-Image-v0": EnvSuite(
        "ptp/PointmassUWall-Image-Test-v0",
        "distance",
        oracle_steps=pointmass_oracle_steps,
        images=True,
    ),
}


#: ``latent_planner(vae, planner)``: ``PlanningWrapper``'s parts for planning in ``vae``'s
#: latent space, given the experiment's ``planner`` section
LatentPlanner = Callable[[ConvVAE, dict[str, Any]], dict[str, Any]]


@dataclass(frozen=True)
class Evaluation:
    """How one evaluation runs a saved model on the test task.

    :param methods: the methods whose models it runs on
    :param tau_mode: MF TDM's horizon mode (``sb3_ptp.common.evaluation.TAU_MODES``)
    :param planned: wrap the model in :class:`~sb3_ptp.PlanningWrapper` (Eq. 3) with the
        experiment's ``planner``
    :param valid_only: give the planner the env's state-validity check
    :param latent_planner: the planner's parts taken from the experiment's VAE (the
        evaluation needs one); they replace those the experiment's ``planner`` names
    :param calibrated: give a TDM's step counts tolerances scaled to the TDM's own error
        floor on its replay buffer's states (:func:`~sb3_ptp.planning.calibrated_tolerances`)
        in place of the default, its moves' lengths: on latents the TDM's error floor is
        large against its moves
    """

    methods: frozenset[str]
    tau_mode: str | None = None
    planned: bool = False
    valid_only: bool = False
    latent_planner: LatentPlanner | None = None
    calibrated: bool = False

    def policy(
        self,
        model: Any,
        suite: EnvSuite,
        planner: dict[str, Any],
        seed: int,
        vae: ConvVAE | None = None,
    ) -> tuple[Any, dict[str, Any]]:
        """The policy to run and the extra arguments of ``evaluate_goal_policy``.

        :param planner: the experiment's ``planner`` section (``{"name": preset,
            **arguments}``, :func:`~sb3_ptp.planning.make_planner`)
        """
        if self.planned:
            kwargs: dict[str, Any] = {"planner": dict(planner)}
            if self.valid_only:
                kwargs["space"] = SubgoalSpace(is_valid=suite.is_valid)
            if self.latent_planner is not None:
                if vae is None:
                    raise ValueError("this evaluation plans in a VAE's latent space: give vae")
                kwargs.update(self.latent_planner(vae, planner))
            if self.calibrated:
                tolerance, reach = calibrated_tolerances(model, replay_buffer_states(model))
                kwargs["value"] = TDMValue(model, tolerance=tolerance, reach=reach)
            return PlanningWrapper(model, seed=seed, **kwargs), {}
        if self.tau_mode == "fixed":  # the short horizon it was trained with, restarting
            return model, {"tau_mode": "fixed", "tau": model.max_tau}
        return model, {"tau_mode": self.tau_mode} if self.tau_mode else {}


def _graph_latent(vae: ConvVAE, planner: dict[str, Any]) -> dict[str, Any]:
    """Graph search over the replay buffer's latents, every node projected."""
    return dict(planner="graph", space=latent_space(vae))


def _step_cem(planner: dict[str, Any]) -> dict[str, Any]:
    """CEM by step counts with the experiment's CEM settings (not its Eq. 3 schedule)."""
    return {"name": "cem", "cem_kwargs": planner.get("cem_kwargs")}


#: The goal-conditioned methods a planner in latent space can run around.
LATENT_METHODS = frozenset({"tdm", "td3_her", "sac_her"})

EVALUATIONS: dict[str, Evaluation] = {
    # MF TDM: told the steps left in the episode (long) or max_tau counting down (short).
    "mf_tdm_long": Evaluation(frozenset({"tdm"}), tau_mode="remaining"),
    "mf_tdm_short": Evaluation(frozenset({"tdm"}), tau_mode="fixed"),
    # Planning TDM (Eq. 3), without and with the state-validity check.
    "planning_tdm": Evaluation(frozenset({"tdm"}), planned=True),
    "planning_tdm_valid": Evaluation(frozenset({"tdm"}), planned=True, valid_only=True),
    # The model-free baselines alone and with the same planner.
    "td3_her": Evaluation(frozenset({"td3_her"})),
    "planning_td3_her": Evaluation(frozenset({"td3_her"}), planned=True),
    "planning_td3_her_valid": Evaluation(frozenset({"td3_her"}), planned=True, valid_only=True),
    "sac_her": Evaluation(frozenset({"sac_her"})),
    "planning_sac_her": Evaluation(frozenset({"sac_her"}), planned=True),
    "planning_sac_her_valid": Evaluation(frozenset({"sac_her"}), planned=True, valid_only=True),
    # The pure model-based baseline.
    "mpc": Evaluation(frozenset({"mpc"})),
    # Planning in a VAE's latent space (image envs, paper Figure 2). PTP: CEM from the
    # latent prior, every candidate projected (Section 4).
    "ptp": Evaluation(LATENT_METHODS, planned=True, latent_planner=latent_planner_kwargs),
    # The paper's ablation: the same CEM, no projection and no check of the sub-goals.
    "planning_no_projection": Evaluation(
        LATENT_METHODS,
        planned=True,
        latent_planner=lambda vae, planner: latent_planner_kwargs(vae, planner, projected=False),
    ),
    # Shortest paths over the replay buffer's latents, nodes projected (plans by steps).
    "graph_latent": Evaluation(LATENT_METHODS, planned=True, latent_planner=_graph_latent),
    # The same with the TDM's tolerances calibrated to its error floor.
    "graph_latent_calibrated": Evaluation(
        frozenset({"tdm"}), planned=True, calibrated=True, latent_planner=_graph_latent
    ),
    # CEM by steps started from the graph's shortest path over the replay buffer's
    # latents, every candidate projected, calibrated tolerances (not in the paper: from
    # the prior, PTP solves nothing here; docs/vae.md).
    "ptp_graph": Evaluation(
        frozenset({"tdm"}),
        planned=True,
        calibrated=True,
        latent_planner=lambda vae, planner: latent_planner_kwargs(
            vae, _step_cem(planner), GraphStart
        ),
    ),
    # Its ablation: the same start, no projection and no check of the sub-goals.
    "graph_start_no_projection": Evaluation(
        frozenset({"tdm"}),
        planned=True,
        calibrated=True,
        latent_planner=lambda vae, planner: latent_planner_kwargs(
            vae, _step_cem(planner), GraphStart, projected=False
        ),
    ),
}
