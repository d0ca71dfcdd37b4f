"""Temporal difference models (TDM) on top of SB3's TD3."""

from sb3_ptp.tdm.buffers import DEFAULT_RELABEL_RATIOS, RELABEL_STRATEGIES, TDMReplayBuffer
from sb3_ptp.tdm.policies import MultiInputPolicy, TDMPolicy
from sb3_ptp.tdm.tdm import TDM

__all__ = [
    "DEFAULT_RELABEL_RATIOS",
    "RELABEL_STRATEGIES",
    "TDM",
    "MultiInputPolicy",
    "TDMPolicy",
    "TDMReplayBuffer",
]
