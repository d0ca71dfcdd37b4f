"""Planning from pixels: the VAE with linear latent dynamics (paper Section 4, Eq. 5)."""

from sb3_ptp.vae.data import VAEDataset, collect_dataset
from sb3_ptp.vae.model import ConvVAE, VAEConfig, images_to_tensor, linear_dynamics_loss
from sb3_ptp.vae.planning import latent_planner_kwargs, latent_space
from sb3_ptp.vae.train import TrainingHistory, train_vae

__all__ = [
    "ConvVAE",
    "TrainingHistory",
    "VAEConfig",
    "VAEDataset",
    "collect_dataset",
    "images_to_tensor",
    "latent_planner_kwargs",
    "latent_space",
    "linear_dynamics_loss",
    "train_vae",
]
