"""Stable-Baselines3 plugin for "Planning with Goal-Conditioned Policies".

- ``TDM``: temporal difference models, TD3 with the remaining horizon as an input
  (paper Eq. 1-2).
- ``PlanningWrapper``: CEM sub-goal planning around any goal-conditioned SB3 model
  (paper Eq. 3).
"""

from sb3_ptp.planning import CEM, PlanningWrapper
from sb3_ptp.tdm import TDM

__all__ = ["CEM", "TDM", "PlanningWrapper"]
__version__ = "0.1.0"
