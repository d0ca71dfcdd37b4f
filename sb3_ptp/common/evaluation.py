"""Success-rate evaluation of goal-conditioned models, with the MF TDM horizon modes."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

#: How the remaining horizon given to a TDM policy evolves during an episode (paper
#: Section 3, "MF TDM"): ``"remaining"``: the steps left in the episode (long horizon,
#: capped at the model's ``max_tau``); ``"fixed"``: a short ``tau`` counting down to 0 and
#: restarting (short horizon); ``None``: no horizon (e.g. TD3+HER).
TAU_MODES = (None, "remaining", "fixed")


def horizon_for_step(
    mode: str | None, step: np.ndarray, episode_steps: int, tau: int | None, max_tau: int
) -> np.ndarray | None:
    """Remaining horizon given to the policy at 0-based ``step`` of the episode.

    ``"remaining"``: ``min(episode_steps - 1 - step, max_tau)``; ``"fixed"``:
    ``tau - step mod (tau + 1)`` (``tau`` .. 0, then again ``tau``).
    """
    if mode is None:
        return None
    if mode == "remaining":
        return np.minimum(episode_steps - 1 - step, max_tau)
    if mode == "fixed":
        if tau is None or tau < 0:
            raise ValueError("The 'fixed' horizon mode needs tau >= 0.")
        return tau - step % (tau + 1)
    raise ValueError(f"Unknown horizon mode {mode!r}; use one of {TAU_MODES}.")


def evaluate_goal_policy(
    model: BaseAlgorithm,
    env: VecEnv,
    n_episodes: int = 100,
    tau_mode: str | None = None,
    tau: int | None = None,
    episode_steps: int | None = None,
    deterministic: bool = True,
    seed: int | None = None,
    final_info_keys: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Run ``n_episodes`` episodes and measure where they end.

    :param model: a TDM (give ``tau_mode``) or any SB3 goal-conditioned model
    :param env: VecEnv of the evaluation task (episodes are spread over its envs)
    :param n_episodes: number of episodes
    :param tau_mode: one of :data:`TAU_MODES`
    :param tau: the short horizon of the ``"fixed"`` mode
    :param episode_steps: episode length for ``"remaining"`` (default: the env's time limit)
    :param deterministic: deterministic actions
    :param seed: seed of the evaluation env
    :param final_info_keys: numeric ``info`` entries averaged over the episodes' last
        steps, reported as ``final_<key>`` (e.g. ``"puck_distance"``)
    :return: ``success_rate`` (final ``info["is_success"]``), ``success_rate_1.5`` (final
        distance < 1.5, when ``info["distance"]`` exists), ``final_distance`` (mean),
        ``mean_steps_to_success`` (first step with ``is_success``, over the episodes that
        had one) and the per-episode lists (``first_success_steps`` with None for
        episodes never successful, ``starts`` and ``goals`` as achieved / desired goal at
        the episode's first step, ``ends`` as achieved goal at its last step)
    """
    if tau_mode not in TAU_MODES:
        raise ValueError(f"Unknown horizon mode {tau_mode!r}; use one of {TAU_MODES}.")
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be at least 1, got {n_episodes}.")
    if episode_steps is None:
        spec = env.get_attr("spec", indices=[0])[0]
        episode_steps = spec.max_episode_steps if spec is not None else None
        if tau_mode == "remaining" and episode_steps is None:
            raise ValueError(
                "The 'remaining' mode needs episode_steps (the env has no time limit)."
            )
    max_tau = int(getattr(model, "max_tau", 0))
    n_envs = env.num_envs
    targets = np.array([(n_episodes + i) // n_envs for i in range(n_envs)])
    counts = np.zeros(n_envs, dtype=int)
    steps = np.zeros(n_envs, dtype=int)
    successes: list[float] = []
    distances: list[float] = []
    final_infos: dict[str, list[float]] = {key: [] for key in final_info_keys}
    first_success_steps: list[int | None] = []
    starts: list[np.ndarray] = []
    goals: list[np.ndarray] = []
    ends: list[np.ndarray] = []
    if seed is not None:
        env.seed(seed)
    obs = env.reset()
    episode_starts = np.ones(n_envs, dtype=bool)
    episode_start_obs = [
        (obs["achieved_goal"][i].copy(), obs["desired_goal"][i].copy()) for i in range(n_envs)
    ]
    first_success: list[int | None] = [None] * n_envs
    while (counts < targets).any():
        horizon = horizon_for_step(tau_mode, steps, episode_steps or 0, tau, max_tau)
        extra = {} if horizon is None else {"tau": horizon}
        actions, _ = model.predict(
            obs, episode_start=episode_starts, deterministic=deterministic, **extra
        )
        obs, _, dones, infos = env.step(actions)
        steps += 1
        episode_starts = dones
        for i, info in enumerate(infos):
            if first_success[i] is None and info.get("is_success", False):
                first_success[i] = int(steps[i])
        for i in np.flatnonzero(dones):
            if counts[i] < targets[i]:
                successes.append(float(infos[i].get("is_success", False)))
                if "distance" in infos[i]:
                    distances.append(float(infos[i]["distance"]))
                for key, values in final_infos.items():
                    values.append(float(infos[i][key]))
                first_success_steps.append(first_success[i])
                starts.append(episode_start_obs[i][0])
                goals.append(episode_start_obs[i][1])
                ends.append(np.array(infos[i]["terminal_observation"]["achieved_goal"]))
                counts[i] += 1
            steps[i] = 0
            first_success[i] = None
            episode_start_obs[i] = (obs["achieved_goal"][i].copy(), obs["desired_goal"][i].copy())
    reached = [step for step in first_success_steps if step is not None]
    result: dict[str, Any] = {
        "n_episodes": len(successes),
        "success_rate": float(np.mean(successes)),
        "mean_steps_to_success": float(np.mean(reached)) if reached else None,
        "successes": successes,
        "first_success_steps": first_success_steps,
        "starts": starts,
        "goals": goals,
        "ends": ends,
    }
    for key, values in final_infos.items():
        result[f"final_{key}"] = float(np.mean(values))
    if distances:
        result["success_rate_1.5"] = float(np.mean(np.asarray(distances) < 1.5))
        result["final_distance"] = float(np.mean(distances))
        result["distances"] = distances
    return result
