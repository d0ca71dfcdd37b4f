"""The PlanningWrapper settings that plan in a VAE's latent space (PTP, paper Section 4)."""

from __future__ import annotations

from typing import Any

from sb3_ptp.vae.model import ConvVAE


def latent_planner_kwargs(
    vae: ConvVAE, projected: bool = True, cem_start: str = "gaussian"
) -> dict[str, Any]:
    """``PlanningWrapper`` keyword arguments for CEM over ``vae``'s latents.

    CEM's first population comes from ``cem_start`` with the VAE's latent prior as its
    spread (``init_mean``, ``init_std``). ``projected``: every candidate and the chosen
    sub-goal go through ``vae.project`` (decode, then encode; PTP); otherwise neither
    projected nor checked (``keep_near_seen=False``), the paper's ablation.
    """
    checks: dict[str, Any] = {"project": vae.project} if projected else {"keep_near_seen": False}
    return dict(init_mean=vae.prior_mean, init_std=vae.prior_std, cem_start=cem_start, **checks)
