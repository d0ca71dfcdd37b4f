"""The planner's parts that plan in a VAE's latent space (PTP, paper Section 4)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sb3_ptp.planning.density import SubgoalDensity
from sb3_ptp.planning.planners import make_planner
from sb3_ptp.planning.space import SubgoalSpace
from sb3_ptp.planning.starts import PriorStart
from sb3_ptp.vae.model import ConvVAE


def latent_space(vae: ConvVAE, projected: bool = True) -> SubgoalSpace:
    """The sub-goal space of ``vae``'s latents: every candidate projected (decode, then
    encode; PTP), or, with ``projected=False``, neither projected nor checked (the paper's
    ablation)."""
    if projected:
        return SubgoalSpace(project=vae.project)
    return SubgoalSpace(keep_near_seen=False)


def latent_planner_kwargs(
    vae: ConvVAE,
    planner: str | Mapping[str, Any] = "paper",
    start: type[PriorStart] = PriorStart,
    projected: bool = True,
    density: SubgoalDensity | str | None = None,
) -> dict[str, Any]:
    """``PlanningWrapper``'s ``planner`` and ``space`` for CEM over ``vae``'s latents.

    :param planner: a CEM preset (``"paper"``: PTP, Eq. 3; ``"cem"``: by step counts) or a
        config mapping ``{"name": preset, **arguments}``
    :param start: where CEM's first population comes from, with the VAE's latent prior as
        its centre and spread (:class:`PriorStart`, ``SeenStart`` or ``GraphStart``)
    :param projected: project every candidate (:func:`latent_space`)
    :param density: in place of the projection, a density of the seen latents (a fitted
        :class:`~sb3_ptp.planning.density.SubgoalDensity`, or ``"fit"``: fit on the
        replay buffer's latents), whose base space CEM searches (the paper's Section 6
        future work, with the density's check alone; ``projected`` is then unused); the
        start then comes from the density, not the latent prior
    """
    spec = {"name": planner} if isinstance(planner, str) else dict(planner)
    spec["start"] = start(mean=vae.prior_mean, std=vae.prior_std)
    if density is not None:  # the density's own check in place of projection and seen latents
        space = SubgoalSpace(density=density, keep_near_seen=False)
    else:
        space = latent_space(vae, projected)
    return dict(planner=make_planner(spec), space=space)
