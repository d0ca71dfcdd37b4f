"""The VAE of the image experiments: data, shapes, Eq. 5, training, save and load."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from torch import nn

import gym_ptp  # noqa: F401  (registers the ids)
from gym_ptp.envs.state_stamp import clear_stamp, stamp_state
from sb3_ptp.vae import (
    ConvVAE,
    VAEConfig,
    VAEDataset,
    collect_dataset,
    images_to_tensor,
    linear_dynamics_loss,
    train_vae,
)
from sb3_ptp.vae.train import held_out_loss


@pytest.fixture(scope="module")
def dataset() -> VAEDataset:
    env = gym.make("ptp/PointmassUWall-Image-v0")
    data = collect_dataset(env, 300, seed=0, progress_bar=False)
    env.close()
    return data


def test_dataset_holds_transitions_with_true_states(dataset: VAEDataset) -> None:
    samples = dataset.samples
    assert len(dataset) == 300 and dataset.image_shape == (48, 48, 3) and dataset.action_dim == 2
    assert samples["image"].dtype == np.uint8
    # one random action of at most 0.25 moves the disc at most that far (walls stop it)
    moved = np.linalg.norm(samples["next_state"] - samples["state"], axis=1)
    assert (moved <= 0.25 + 1e-5).all() and moved.max() > 0.1
    assert (np.abs(samples["action"]) <= 1).all()
    assert len({image.tobytes() for image in samples["image"]}) == 300
    # the states are spread over the arena (the training reset distribution)
    assert samples["state"].std(axis=0).min() > 1.0


def test_dataset_of_the_sawyer_image_env() -> None:
    """The Sawyer push-and-reach image id gives triples too: 4-D states (hand and puck),
    2-D actions, images that change with the state."""
    env = gym.make("ptp/SawyerPushAndReach-Image-v0")
    data = collect_dataset(env, 12, seed=0, progress_bar=False)
    env.close()
    samples = data.samples
    assert data.image_shape == (48, 48, 3) and data.action_dim == 2
    assert samples["state"].shape == (12, 4) and samples["next_state"].shape == (12, 4)
    assert samples["image"].dtype == np.uint8 and samples["next_image"].dtype == np.uint8
    moved = np.linalg.norm(samples["next_state"] - samples["state"], axis=1) > 0.01
    unstamped = (clear_stamp(samples["image"]), clear_stamp(samples["next_image"]))
    changed = (unstamped[0] != unstamped[1]).any(axis=(1, 2, 3))
    assert moved.any() and changed[moved].all()


def test_dataset_save_load_and_bad_files(dataset: VAEDataset, tmp_path: Path) -> None:
    path = dataset.save(tmp_path / "data")
    loaded = VAEDataset.load(path)
    assert isinstance(loaded.samples, np.memmap)
    np.testing.assert_array_equal(loaded.samples["next_image"], dataset.samples["next_image"])
    corrupt = tmp_path / "corrupt.npy"
    corrupt.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ValueError, match="not a readable VAE dataset"):
        VAEDataset.load(corrupt)
    np.save(tmp_path / "other.npy", np.zeros(5))
    with pytest.raises(ValueError, match="needs the fields"):
        VAEDataset.load(tmp_path / "other.npy")
    with pytest.raises(ValueError, match="non-empty"):
        VAEDataset(dataset.samples[:0])


def test_collect_refuses_an_env_without_images() -> None:
    with pytest.raises(ValueError, match="image goal env"):
        collect_dataset(gym.make("ptp/PointmassUWall-v0"), 10, progress_bar=False)


#: the VAE the Figure 2 grid trained (Eq. 5, 48 x 48 pointmass images)
TRAINED_VAE = Path(__file__).resolve().parents[1] / (
    "benchmarks/results/runs_fig2/pointmass_fig2/vae/vae.pt"
)


def test_project_keeps_data_and_pulls_far_points_toward_it() -> None:
    """``project`` (paper Section 4) on a trained VAE: the latent of an image it was
    trained on moves little (measured: 6% of the mean distance between two data
    latents), and a latent four prior deviations out comes more than twice as close to
    the data (measured: from 10.4 to 4.3 from the nearest data latent, one projection)."""
    vae = ConvVAE.load(TRAINED_VAE)
    env = gym.make("ptp/PointmassUWall-Image-v0")
    data = vae.embed(collect_dataset(env, 200, seed=1, progress_bar=False).samples["image"])
    env.close()
    pairwise = np.linalg.norm(data[:, None] - data[None], axis=-1)
    spread = pairwise[np.triu_indices(len(data), 1)].mean()
    moved = np.linalg.norm(vae.project(data) - data, axis=1)
    assert moved.mean() < 0.15 * spread

    signs = np.random.default_rng(0).choice([-1.0, 1.0], size=(50, vae.config.latent_dim))
    far = vae.prior_mean + 4 * vae.prior_std * signs

    def to_data(latents: np.ndarray) -> np.ndarray:
        return np.linalg.norm(latents[:, None] - data[None], axis=-1).min(axis=1)

    assert to_data(vae.project(far)).mean() < 0.5 * to_data(far).mean()


def test_shapes_dtypes_encode_decode_project() -> None:
    model = ConvVAE(latent_dim=16)
    images = np.random.default_rng(0).integers(0, 256, (5, 48, 48, 3), dtype=np.uint8)
    latents = model.embed(images)
    assert latents.shape == (5, 16) and latents.dtype == np.float32
    decoded = model.decode_images(latents)
    assert decoded.shape == (5, 48, 48, 3) and decoded.dtype == np.uint8
    projected = model.project(latents)
    assert projected.shape == (5, 16) and projected.dtype == np.float32
    np.testing.assert_allclose(model.embed(images.transpose(0, 3, 1, 2)), latents, rtol=1e-5)
    assert sum(p.numel() for p in model.encoder.parameters()) > 0
    assert model.encoder(th.zeros(1, 3, 48, 48)).shape == (1, 576)  # the authors' 576
    for size in (32, 64, 84):  # other sizes get matching decoders
        other = ConvVAE(image_size=size, latent_dim=4)
        assert other.decode(th.zeros(2, 4)).shape == (2, 3, size, size)


def test_bad_images_are_refused() -> None:
    model = ConvVAE()
    with pytest.raises(ValueError, match="uint8"):
        model.embed(np.zeros((2, 48, 48, 3), np.float32))
    with pytest.raises(ValueError, match="48x48x3"):
        model.embed(np.zeros((2, 32, 32, 3), np.uint8))
    with pytest.raises(ValueError, match="batch of uint8 images"):
        model.embed(np.zeros((48, 48, 3), np.uint8))


def test_latents_of_another_size_are_refused() -> None:
    model = ConvVAE(latent_dim=16)
    for bad in (np.zeros((2, 8)), np.zeros(16)):
        for method in (model.project, model.decode_images):
            with pytest.raises(ValueError, match=r"latents of shape \(n, 16\)"):
                method(bad)


def test_stamp_only_differences_give_identical_latents() -> None:
    model = ConvVAE()
    image = np.random.default_rng(1).integers(0, 256, (48, 48, 3), dtype=np.uint8)
    a = stamp_state(image.copy(), np.array([1.5, -2.0], np.float32))
    b = stamp_state(image.copy(), np.array([-3.25, 0.5], np.float32))
    assert not np.array_equal(a, b)
    np.testing.assert_array_equal(model.embed(a[None]), model.embed(b[None]))
    assert th.equal(images_to_tensor(a[None], 48), images_to_tensor(b[None], 48))


def test_linear_dynamics_loss_is_zero_exactly_for_linear_data() -> None:
    th.manual_seed(0)
    latents, actions = th.randn(64, 4), th.randn(64, 2)
    dynamics = nn.Linear(6, 4)
    with th.no_grad():
        next_latents = dynamics(th.cat([latents, actions], dim=1))
    assert linear_dynamics_loss(latents, actions, next_latents, dynamics).item() < 1e-10
    bent = next_latents + 0.1 * latents.square()
    assert linear_dynamics_loss(latents, actions, bent, dynamics).item() > 1e-3
    config = VAEConfig(action_dim=2, dynamics_weight=1.0)
    terms = ConvVAE(config).loss(th.rand(4, 3, 48, 48), th.randn(4, 2), th.rand(4, 3, 48, 48))
    assert terms["dynamics"].item() > 0
    expected = terms["reconstruction"] + 7.5 * terms["kl"] + terms["dynamics"]
    assert terms["loss"].item() == pytest.approx(expected.item(), rel=1e-6)


def test_short_training_lowers_the_held_out_loss(dataset: VAEDataset, tmp_path: Path) -> None:
    """Six epochs on 270 images: the held-out loss falls well below the untrained
    model's (measured: about 4800 nats per image untrained, about 2400 after)."""
    th.manual_seed(0)
    model = ConvVAE(VAEConfig(latent_dim=8, action_dim=2, dynamics_weight=1.0))
    _, held_out = dataset.split(0.1, seed=0)  # the split train_vae makes with seed 0
    untrained = held_out_loss(model, dataset, held_out)["loss"]
    history = train_vae(
        model, dataset, epochs=6, batch_size=32, tensorboard_log=tmp_path, progress_bar=False
    )
    last = history.held_out[-1]["loss"]
    assert last < 0.65 * untrained, (untrained, last)
    assert len(history.train) == 6 and history.images_per_second > 0
    events = EventAccumulator(str(tmp_path)).Reload()
    scalars = events.Tags()["scalars"]
    assert {"vae/held_out_loss", "vae/train_loss", "vae/held_out_dynamics"} <= set(scalars)
    assert [event.step for event in events.Scalars("vae/held_out_loss")] == list(range(6))
    assert events.Scalars("vae/held_out_loss")[-1].value == pytest.approx(last, rel=1e-5)
    assert "vae/reconstructions" in events.Tags()["images"]
    assert model.config.prior_std is not None and len(model.config.prior_std) == 8
    path = model.save(tmp_path / "vae")
    loaded = ConvVAE.load(path)
    images = dataset.samples["image"][:10]
    np.testing.assert_array_equal(loaded.embed(images), model.embed(images))
    assert loaded.config == model.config


@pytest.mark.parametrize(
    "patience, losses, epochs_run",
    [
        (0, [5.0, 4.0, 3.0, 3.5, 2.0], 4),  # the first epoch without a better loss
        (2, [5.0, 4.0, 4.5, 3.9, 4.1, 4.2, 1.0], 6),  # two such epochs in a row
        (None, [5.0, 6.0, 7.0, 8.0], 4),  # every epoch
    ],
)
def test_early_stopping_counts_epochs_without_a_better_held_out_loss(
    dataset: VAEDataset,
    monkeypatch: pytest.MonkeyPatch,
    patience: int | None,
    losses: list[float],
    epochs_run: int,
) -> None:
    scripted = iter(losses)
    monkeypatch.setattr(
        "sb3_ptp.vae.train.held_out_loss", lambda *args, **kwargs: {"loss": next(scripted)}
    )
    small = VAEDataset(dataset.samples[:40])  # the losses are scripted: any data will do
    model = ConvVAE(VAEConfig(latent_dim=4))
    history = train_vae(
        model, small, epochs=len(losses), batch_size=64, patience=patience, progress_bar=False
    )
    assert len(history.held_out) == epochs_run
    assert history.stopped_early == (epochs_run < len(losses))
    for bad in (-1, 1.5):
        with pytest.raises(ValueError, match="patience must be"):
            train_vae(model, small, epochs=1, patience=bad, progress_bar=False)


def test_mismatched_empty_or_truncated_files_are_refused(
    dataset: VAEDataset, tmp_path: Path
) -> None:
    model = ConvVAE(VAEConfig(latent_dim=4))
    path = model.save(tmp_path / "vae")
    weights = path.read_bytes()
    other = ConvVAE(VAEConfig(latent_dim=6))
    th.save(other.state_dict(), path)
    with pytest.raises(ValueError, match="do not match its config"):
        ConvVAE.load(path)
    for broken in (b"", weights[: len(weights) // 2]):
        path.write_bytes(broken)
        with pytest.raises(ValueError, match="cannot read the VAE weights"):
            ConvVAE.load(path)
    path.write_bytes(weights)
    assert ConvVAE.load(path).config == model.config
    th.save(model, path)  # a whole pickled module: weights_only loading refuses it
    with pytest.raises(ValueError, match="cannot read the VAE weights"):
        ConvVAE.load(path)
    path.write_bytes(weights)
    (tmp_path / "vae.json").write_text("{not json")
    with pytest.raises(ValueError, match="cannot read the VAE config"):
        ConvVAE.load(path)
    with pytest.raises(ValueError, match="dataset images are"):
        train_vae(ConvVAE(image_size=32), dataset, epochs=1, progress_bar=False)


def test_nan_latents_of_a_broken_model_are_refused() -> None:
    model = ConvVAE(VAEConfig(latent_dim=4))
    images = np.zeros((2, 48, 48, 3), np.uint8)
    latents = model.embed(images)
    with th.no_grad():  # a broken decoder: the encoder alone still gives finite latents
        next(model.decoder.parameters()).fill_(float("nan"))
    assert np.isfinite(model.embed(images)).all()
    with pytest.raises(FloatingPointError, match="NaN or inf latents"):
        model.project(latents)
    with th.no_grad():
        next(model.encoder.parameters()).fill_(float("nan"))
    with pytest.raises(FloatingPointError, match="NaN or inf latents"):
        model.embed(images)


def test_pictures_of_the_pipeline_are_written(dataset: VAEDataset, tmp_path: Path) -> None:
    """Reconstructions next to inputs, latents coloured by position, and the strip of
    decoded sub-goals beside the path: each written as a non-blank PNG, with one panel
    per input image and per sub-goal."""
    import matplotlib.image

    from sb3_ptp.planning.plans import Plan
    from sb3_ptp.vae.plotting import (
        plot_latents_by_position,
        plot_planned_subgoals,
        plot_reconstructions,
    )

    model = ConvVAE(VAEConfig(latent_dim=4))
    images = dataset.samples["image"][:6]
    latents = model.embed(dataset.samples["image"][:100])
    subgoals = latents[:3]
    plans = [
        Plan(
            step=step,
            start=latents[0],
            goal=latents[9],
            subgoals=subgoals[step:],
            segment_values=np.zeros(4 - step),
            objective=0.0,
            seconds=0.1,
        )
        for step in (0, 1)
    ]
    path = dataset.samples["state"][:20]
    files = {name: tmp_path / f"{name}.png" for name in ("reconstructions", "latents", "subgoals")}
    written = {
        "reconstructions": plot_reconstructions(model, images, files["reconstructions"]),
        "latents": plot_latents_by_position(
            latents, dataset.samples["state"][:100], files["latents"]
        ),
        "subgoals": plot_planned_subgoals(
            model, path, plans, path[-1], [dataset.samples["state"][:3]], files["subgoals"]
        ),
    }
    for name, filename in files.items():
        picture = matplotlib.image.imread(filename)
        assert picture.ndim == 3 and picture.std() > 0.01, name  # not a blank canvas
    assert len(written["reconstructions"].axes) == 2 * len(images)
    # the map, then one image per sub-goal of each plan (3 + 2)
    assert len(written["subgoals"].axes) == 1 + 3 + 2
