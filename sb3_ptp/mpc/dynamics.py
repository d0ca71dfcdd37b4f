"""A learned dynamics model for the model-based baseline of the paper's Figure 1: an
ensemble of small MLPs predicting the change of the state, ``s_t+1 - s_t``, from
``(s_t, a_t)``, trained on the same kind of transitions the other methods see."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch as th
from torch import nn


@dataclass
class DynamicsConfig:
    """Everything needed to rebuild a :class:`DynamicsEnsemble`.

    :param state_dim: size of the state (the goal env's ``observation``)
    :param action_dim: size of the action
    :param n_models: ensemble members (each trained on its own bootstrap of the data)
    :param net_arch: hidden layer sizes
    """

    state_dim: int
    action_dim: int
    n_models: int = 5
    net_arch: list[int] = field(default_factory=lambda: [200, 200])


class DynamicsEnsemble(nn.Module):
    """``n_models`` MLPs ``(s, a) -> s' - s`` on normalised inputs and targets; the
    prediction is the members' mean.

    :param config: the layout
    """

    def __init__(self, config: DynamicsConfig) -> None:
        super().__init__()
        self.config = config
        dims = [config.state_dim + config.action_dim, *config.net_arch, config.state_dim]

        def member() -> nn.Sequential:
            layers: list[nn.Module] = []
            for fan_in, fan_out in zip(dims[:-2], dims[1:-1], strict=True):
                layers += [nn.Linear(fan_in, fan_out), nn.ReLU()]
            return nn.Sequential(*layers, nn.Linear(dims[-2], dims[-1]))

        self.members = nn.ModuleList(member() for _ in range(config.n_models))
        for name, size in (("input", dims[0]), ("delta", config.state_dim)):
            self.register_buffer(f"{name}_mean", th.zeros(size))
            self.register_buffer(f"{name}_std", th.ones(size))

    def forward(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """Predicted next states ``(n, state_dim)`` (the ensemble mean), batched."""
        return self._next_states(
            states, actions, lambda x: th.stack([member(x) for member in self.members]).mean(0)
        )

    def sampled_forward(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """Predicted next states with the batch cut into ``n_models`` contiguous blocks,
        each predicted by one member (PETS' trajectory sampling): a row rolled out step
        after step follows one member all the way, at ``1 / n_models`` of the mean's cost."""

        def deltas(inputs: th.Tensor) -> th.Tensor:
            blocks = inputs.tensor_split(len(self.members))
            return th.cat([member(block) for member, block in zip(self.members, blocks)])

        return self._next_states(states, actions, deltas)

    def _next_states(
        self,
        states: th.Tensor,
        actions: th.Tensor,
        deltas: Callable[[th.Tensor], th.Tensor],
    ) -> th.Tensor:
        """``states`` plus the change ``deltas`` predicts, both in normalised units."""
        inputs = (th.cat([states, actions], dim=-1) - self.input_mean) / self.input_std
        return states + deltas(inputs) * self.delta_std + self.delta_mean

    def fit(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        next_states: np.ndarray,
        epochs: int = 50,
        batch_size: int = 256,
        learning_rate: float = 1e-3,
        seed: int = 0,
    ) -> list[float]:
        """Train every member on its bootstrap sample of the transitions (MSE on the
        normalised state change); returns the mean training loss of each epoch.

        :raises ValueError: for mismatched shapes or non-finite data
        """
        states, actions, next_states = (
            np.asarray(x, np.float32) for x in (states, actions, next_states)
        )
        n = len(states)
        if not (
            actions.shape == (n, self.config.action_dim)
            and states.shape == next_states.shape == (n, self.config.state_dim)
        ):
            raise ValueError(
                f"expected states and next states ({n}, {self.config.state_dim}) and actions "
                f"({n}, {self.config.action_dim}), got {states.shape}, {next_states.shape}, "
                f"{actions.shape}"
            )
        if not all(np.isfinite(x).all() for x in (states, actions, next_states)):
            raise ValueError("the transitions contain NaN or inf")
        inputs = np.concatenate([states, actions], axis=1)
        deltas = next_states - states
        for name, data in (("input", inputs), ("delta", deltas)):
            getattr(self, f"{name}_mean").copy_(th.as_tensor(data.mean(axis=0)))
            getattr(self, f"{name}_std").copy_(th.as_tensor(data.std(axis=0) + 1e-6))
        x = (th.as_tensor(inputs) - self.input_mean) / self.input_std
        y = (th.as_tensor(deltas) - self.delta_mean) / self.delta_std
        generator = np.random.default_rng(seed)
        samples = [th.as_tensor(generator.integers(0, n, n)) for _ in self.members]
        optimizer = th.optim.Adam(self.parameters(), lr=learning_rate)
        losses = []
        for _ in range(epochs):
            order = th.as_tensor(generator.permutation(n))
            total = 0.0
            for start in range(0, n, batch_size):
                rows = order[start : start + batch_size]
                loss = sum(
                    (member(x[sample[rows]]) - y[sample[rows]]).square().mean()
                    for member, sample in zip(self.members, samples, strict=True)
                )
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                total += loss.item() * len(rows)
            losses.append(total / n / len(self.members))
        return losses

    def save(self, path: str | Path) -> Path:
        path = Path(path).with_suffix(".pt")
        path.parent.mkdir(parents=True, exist_ok=True)
        th.save({"config": asdict(self.config), "state": self.state_dict()}, path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> DynamicsEnsemble:
        data = th.load(Path(path).with_suffix(".pt"), weights_only=True)
        model = cls(DynamicsConfig(**data["config"]))
        model.load_state_dict(data["state"])
        return model
