"""The model-based baseline: random-shooting MPC with a learned dynamics ensemble."""

from sb3_ptp.mpc.dynamics import DynamicsConfig, DynamicsEnsemble
from sb3_ptp.mpc.mpc import RandomShootingMPC, collect_transitions

__all__ = ["DynamicsConfig", "DynamicsEnsemble", "RandomShootingMPC", "collect_transitions"]
