"""Actor and fused twin critics of TDM, conditioned on the goal and the remaining horizon tau.

For ReLU networks on the default features (observation, goal and tau concatenated),
training computes the gradients with explicit matrix products into preallocated tensors
(:class:`Workspace`) instead of autograd: the same gradients (tests compare them),
without building a graph or allocating fresh memory at each step. Any other
``activation_fn`` or a ``features_extractor_class`` trains through autograd.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.preprocessing import get_action_dim, preprocess_obs
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_ptp.common.fast_ops import relu_backward_
from sb3_ptp.common.validation import is_whole_number

TAU_KEY = "tau"
#: the entries of the Dict observation that the networks see
INPUT_KEYS = ("observation", "desired_goal", TAU_KEY)


def check_tau(tau: np.ndarray | th.Tensor, max_tau: int) -> None:
    """Refuse remaining horizons that are not whole numbers in [0, max_tau] (NaN too):
    the networks were trained on the integers ``tau / max_tau`` only."""
    tau = th.as_tensor(tau)
    if not (
        th.isfinite(tau).all()
        and (tau >= 0).all()
        and (tau <= max_tau).all()
        and (tau == tau.round()).all()
    ):
        raise ValueError(f"tau must be whole numbers in [0, max_tau={max_tau}], got {tau!r}.")


def as_tau_column(tau: th.Tensor | float | int, batch_size: int, device: th.device) -> th.Tensor:
    """Turn a scalar, (batch,) or (batch, 1) tau into a float (batch, 1) tensor."""
    tau = th.as_tensor(tau, dtype=th.float32, device=device).reshape(-1, 1)
    return tau.expand(batch_size, 1) if tau.shape[0] == 1 else tau


class Workspace:
    """Named output tensors reused from one training step to the next."""

    def __init__(self) -> None:
        self._tensors: dict[str, th.Tensor] = {}

    def get(self, name: str, like: th.Tensor, *shape: int) -> th.Tensor:
        """The tensor ``name`` of ``shape`` (dtype and device of ``like``), made on first use."""
        tensor = self._tensors.get(name)
        if tensor is None or tensor.shape != shape:
            tensor = self._tensors[name] = like.new_empty(shape)
        return tensor


def layer_params(
    weights: list[nn.Parameter] | nn.ParameterList, biases: list[nn.Parameter] | nn.ParameterList
) -> tuple[tuple[nn.Parameter, nn.Parameter], ...]:
    """The layers' (weight, bias) parameters as a plain tuple, for the training loops.

    Reading a parameter through ``nn.ParameterList`` or ``Module.__getattr__`` costs 1-5 us,
    and an update reads about 50. The tuple holds the module's own Parameter objects,
    which it keeps through ``load_state_dict`` and, with torch's default conversion
    settings, through ``.to()`` and ``.cuda()`` (a test checks).
    """
    return tuple(zip(weights, biases, strict=True))


def init_grads(module: nn.Module) -> None:
    """Give every parameter a zero ``.grad`` that the explicit backward passes write into."""
    for param in module.parameters():
        param.grad = th.zeros_like(param)


class BatchedMLP(nn.Module):
    """``n_nets`` MLPs of the same shape run as one network with batched matmuls.

    Each layer is ``x @ W_k + b_k`` for every net ``k`` at once (``torch.baddbmm``);
    weights and biases are initialised like ``nn.Linear``, so the nets learn what
    ``n_nets`` separate networks would.

    :param n_nets: number of networks
    :param in_dim: input size
    :param out_dim: output size (linear output)
    :param net_arch: hidden layer sizes
    :param activation_fn: hidden activation (the explicit gradients need ``nn.ReLU``)
    """

    def __init__(
        self,
        n_nets: int,
        in_dim: int,
        out_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
    ) -> None:
        super().__init__()
        dims = [in_dim, *net_arch, out_dim]
        self.n_nets = n_nets
        self.activation = activation_fn()
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(dims[:-1], dims[1:], strict=True):
            bound = 1.0 / math.sqrt(fan_in)
            weight = th.empty(n_nets, fan_in, fan_out).uniform_(-bound, bound)
            self.weights.append(nn.Parameter(weight))
            self.biases.append(nn.Parameter(th.empty(n_nets, 1, fan_out).uniform_(-bound, bound)))
        self.layer_params = layer_params(self.weights, self.biases)

    def forward(self, x: th.Tensor) -> th.Tensor:
        """All nets on the same ``x`` (batch, in_dim); returns (n_nets, batch, out_dim)."""
        return self.activations(x)[-1]

    def forward_one(self, x: th.Tensor, index: int = 0) -> th.Tensor:
        """Net ``index`` alone on ``x`` (batch, in_dim); returns (batch, out_dim)."""
        return self.activations_one(x, index)[-1]

    def activations(
        self, x: th.Tensor, workspace: Workspace | None = None, name: str = ""
    ) -> list[th.Tensor]:
        """Input and every layer's output (after the activation) of all nets; with a
        ``workspace``, ReLU into reused tensors (the explicit-gradient path)."""
        outputs = [x.expand(self.n_nets, *x.shape)]
        last = len(self.layer_params) - 1
        for i, (weight, bias) in enumerate(self.layer_params):
            if workspace is None:  # autograd-friendly
                out = th.baddbmm(bias, outputs[-1], weight)
                out = self.activation(out) if i < last else out
            else:
                out = workspace.get(f"{name}{i}", x, self.n_nets, x.shape[0], weight.shape[2])
                th.baddbmm(bias, outputs[-1], weight, out=out)
                if i < last:
                    out.clamp_(min=0.0)
            outputs.append(out)
        return outputs

    def activations_one(
        self, x: th.Tensor, index: int, workspace: Workspace | None = None, name: str = ""
    ) -> list[th.Tensor]:
        """Input and every layer's output (after the activation) of net ``index``."""
        outputs = [x]
        last = len(self.layer_params) - 1
        for i, (weight, bias) in enumerate(self.layer_params):
            if workspace is None:  # autograd-friendly
                out = th.addmm(bias[index], outputs[-1], weight[index])
                out = self.activation(out) if i < last else out
            else:
                out = workspace.get(f"{name}{i}", x, x.shape[0], weight.shape[2])
                th.addmm(bias[index], outputs[-1], weight[index], out=out)
                if i < last:
                    out.clamp_(min=0.0)
            outputs.append(out)
        return outputs

    def backward(self, outputs: list[th.Tensor], grad: th.Tensor, workspace: Workspace) -> None:
        """Write d loss / d parameters into ``.grad``, given ``grad`` = d loss / d output."""
        for i in reversed(range(len(self.layer_params))):
            weight, bias = self.layer_params[i]
            th.bmm(outputs[i].transpose(1, 2), grad, out=weight.grad)
            th.sum(grad, dim=1, keepdim=True, out=bias.grad)
            if i > 0:
                below = workspace.get(f"grad{i}", grad, *outputs[i].shape)
                th.bmm(grad, weight.transpose(1, 2), out=below)
                grad = relu_backward_(below, outputs[i])

    def input_grad_one(
        self, outputs: list[th.Tensor], grad: th.Tensor, index: int, workspace: Workspace
    ) -> th.Tensor:
        """d loss / d input of net ``index`` (parameters untouched), given d loss / d output."""
        for i in reversed(range(len(self.layer_params))):
            below = workspace.get(f"input_grad{i}", grad, *outputs[i].shape)
            th.mm(grad, self.layer_params[i][0][index].t(), out=below)
            grad = relu_backward_(below, outputs[i]) if i > 0 else below
        return grad


def default_features(obs: dict[str, th.Tensor], max_tau: int) -> th.Tensor:
    """``concat(observation, desired_goal, tau / max_tau)``, the default network input."""
    tau = obs[TAU_KEY] * (1.0 / max_tau)
    return th.cat([obs["observation"], obs["desired_goal"], tau], dim=1).float()


class TDMFeatures(BaseFeaturesExtractor):
    """The default network input ``concat(observation, desired_goal, tau / max_tau)``.

    :param observation_space: Dict with ``observation``, ``desired_goal`` and ``tau``
    :param max_tau: largest remaining horizon (scales tau into [0, 1])
    """

    def __init__(self, observation_space: spaces.Dict, max_tau: int) -> None:
        dim = sum(observation_space[key].shape[0] for key in INPUT_KEYS)
        super().__init__(observation_space, features_dim=dim)
        self.max_tau = max_tau

    def forward(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        return default_features(obs, self.max_tau)


class CustomFeatures(nn.Module):
    """A user's SB3 features extractor on TDM's network inputs (``observation``,
    ``desired_goal``, ``tau``), preprocessed as SB3 preprocesses its policies' inputs.

    :param extractor: the extractor, built on ``input_space``
    :param input_space: Dict space of the network inputs
    :param normalize_images: scale image inputs to [0, 1]
    """

    def __init__(
        self, extractor: BaseFeaturesExtractor, input_space: spaces.Dict, normalize_images: bool
    ) -> None:
        super().__init__()
        self.extractor = extractor
        self.input_space = input_space
        self.normalize_images = normalize_images
        self.features_dim = extractor.features_dim

    def forward(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        inputs = {key: obs[key] for key in INPUT_KEYS}
        return self.extractor(preprocess_obs(inputs, self.input_space, self.normalize_images))


class TDMActor(nn.Module):
    """Deterministic policy ``pi(s, g, tau)``: features, an MLP, a tanh output.

    :param features_extractor: turns the Dict input into a flat feature vector (its
        ``features_dim`` wide)
    :param action_dim: action size
    :param net_arch: hidden layer sizes
    :param activation_fn: hidden activation
    """

    def __init__(
        self,
        features_extractor: TDMFeatures | CustomFeatures,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
    ) -> None:
        super().__init__()
        self.features_extractor = features_extractor
        dims = [features_extractor.features_dim, *net_arch, action_dim]
        self.activation = activation_fn()
        self.layers = nn.ModuleList(
            nn.Linear(fan_in, fan_out) for fan_in, fan_out in zip(dims[:-1], dims[1:], strict=True)
        )
        self.layer_params = layer_params(
            [layer.weight for layer in self.layers], [layer.bias for layer in self.layers]
        )

    def forward(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        """The action of each Dict input (observation, desired_goal, tau)."""
        return self.from_features(self.features_extractor(obs))

    def from_features(self, features: th.Tensor) -> th.Tensor:
        """The action of each feature vector."""
        return self.activations(features)[-1]

    def activations(
        self, x: th.Tensor, workspace: Workspace | None = None, name: str = ""
    ) -> list[th.Tensor]:
        """Input and every layer's output (the activation, then tanh for the action);
        with a ``workspace``, ReLU into reused tensors (the explicit-gradient path)."""
        outputs = [x]
        last = len(self.layer_params) - 1
        for i, (weight, bias) in enumerate(self.layer_params):
            if workspace is None:  # autograd-friendly
                out = th.addmm(bias, outputs[-1], weight.t())
                out = self.activation(out) if i < last else th.tanh(out)
            else:
                out = workspace.get(f"{name}{i}", x, x.shape[0], weight.shape[0])
                th.addmm(bias, outputs[-1], weight.t(), out=out)
                if i < last:
                    out.clamp_(min=0.0)
                else:
                    out.tanh_()
            outputs.append(out)
        return outputs

    def backward(self, outputs: list[th.Tensor], grad: th.Tensor, workspace: Workspace) -> None:
        """Write d loss / d parameters into ``.grad``, given d loss / d action."""
        action = outputs[-1]
        grad = grad * (1.0 - action * action)
        for i in reversed(range(len(self.layer_params))):
            weight, bias = self.layer_params[i]
            th.mm(grad.t(), outputs[i], out=weight.grad)
            th.sum(grad, dim=0, out=bias.grad)
            if i > 0:
                below = workspace.get(f"actor_grad{i}", grad, *outputs[i].shape)
                th.mm(grad, weight, out=below)
                grad = relu_backward_(below, outputs[i])


class TDMCritic(nn.Module):
    """Twin Q functions ``Q_k(s, a, g, tau)`` fused into one :class:`BatchedMLP`.

    Vectorized TDM outputs one value per goal dimension (paper Eq. 2 per dimension),
    the scalar variant one value.

    :param features_extractor: turns the Dict input into a flat feature vector (its
        ``features_dim`` wide)
    :param action_dim: action size
    :param out_dim: values per critic
    :param net_arch: hidden layer sizes
    :param n_critics: number of critics
    :param activation_fn: hidden activation
    """

    def __init__(
        self,
        features_extractor: TDMFeatures | CustomFeatures,
        action_dim: int,
        out_dim: int,
        net_arch: list[int],
        n_critics: int = 2,
        activation_fn: type[nn.Module] = nn.ReLU,
    ) -> None:
        super().__init__()
        self.features_extractor = features_extractor
        in_dim = features_extractor.features_dim + action_dim
        self.q_nets = BatchedMLP(n_critics, in_dim, out_dim, net_arch, activation_fn)

    def forward(self, obs: dict[str, th.Tensor], actions: th.Tensor) -> th.Tensor:
        """All critics on Dict inputs; returns (n_critics, batch, out_dim)."""
        features = self.features_extractor(obs)
        return self.from_features(features, actions)

    def from_features(self, features: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """All critics on feature vectors; returns (n_critics, batch, out_dim)."""
        return self.q_nets(th.cat([features, actions], dim=1))

    def q1_forward(self, obs: dict[str, th.Tensor], actions: th.Tensor) -> th.Tensor:
        """First critic only; returns (batch, out_dim)."""
        features = self.features_extractor(obs)
        return self.q_nets.forward_one(th.cat([features, actions], dim=1), 0)


class TDMPolicy(BasePolicy):
    """Actor, twin critics and their targets for TDM.

    By default the networks see ``concat(observation, desired_goal, tau / max_tau)``
    (:class:`TDMFeatures`); a ``features_extractor_class`` of SB3's kind is built on the
    Dict of those three entries instead, one instance per network (not shared, as in
    TD3). The policy's observation space is the env's Dict space plus a ``"tau"`` Box
    entry, so ``policy.predict`` takes dicts that carry the remaining horizon.

    Updates use explicit gradients (:attr:`explicit_gradients`) where they are exact:
    ReLU MLPs on the default features; otherwise autograd.

    :param observation_space: the goal env's Dict observation space
    :param action_space: Box action space
    :param lr_schedule: learning-rate schedule
    :param max_tau: largest remaining horizon (scales the tau input)
    :param vectorized: one Q output per goal dimension (else one scalar)
    :param net_arch: hidden layers of actor and critics, a list or ``dict(pi=..., qf=...)``
    :param activation_fn: hidden activation of actor and critics
    :param features_extractor_class: SB3 features extractor (default: :class:`TDMFeatures`)
    :param features_extractor_kwargs: its keyword arguments
    :param normalize_images: scale image inputs of a custom extractor to [0, 1]
    :param optimizer_class: optimizer of actor and critics
    :param optimizer_kwargs: its keyword arguments besides the learning rate (Adam
        defaults to its fused implementation, the same update in fewer kernels)
    :param n_critics: number of critics (2 for TD3)
    :param share_features_extractor: must be False (each network has its own extractor)
    :param reward_dim: vectorized TDM's outputs per critic when the env gives its own
        per-dimension rewards (``vector_reward``); default the goal's dimension
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        max_tau: int = 25,
        vectorized: bool = True,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] | None = None,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
        reward_dim: int | None = None,
    ) -> None:
        actor_arch, critic_arch = _check_policy_kwargs(
            net_arch,
            activation_fn,
            features_extractor_class,
            n_critics,
            share_features_extractor,
            optimizer_class,
        )
        if TAU_KEY not in observation_space.spaces:
            tau_space = spaces.Box(0.0, float(max_tau), (1,), dtype=np.float32)
            observation_space = spaces.Dict({**observation_space.spaces, TAU_KEY: tau_space})
        optimizer_kwargs = dict(optimizer_kwargs or {})
        if issubclass(optimizer_class, th.optim.Adam) and not {"fused", "foreach"} & set(
            optimizer_kwargs
        ):
            optimizer_kwargs["fused"] = True
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class=features_extractor_class or TDMFeatures,
            features_extractor_kwargs=features_extractor_kwargs,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            squash_output=True,
            normalize_images=normalize_images,
        )
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self.custom_features = features_extractor_class is not None
        self.max_tau = max_tau
        self.vectorized = vectorized
        self.n_critics = n_critics
        self.input_space = spaces.Dict({key: observation_space[key] for key in INPUT_KEYS})
        goal_dim = observation_space["desired_goal"].shape[0]
        action_dim = get_action_dim(action_space)
        q_dim = (reward_dim or goal_dim) if vectorized else 1
        self.reward_dim = reward_dim

        def actor() -> TDMActor:
            return TDMActor(self.make_input_features(), action_dim, actor_arch, activation_fn)

        def critic() -> TDMCritic:
            features = self.make_input_features()
            return TDMCritic(features, action_dim, q_dim, critic_arch, n_critics, activation_fn)

        self.actor, self.actor_target = actor(), actor()
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic, self.critic_target = critic(), critic()
        self.critic_target.load_state_dict(self.critic.state_dict())
        for module in (self.actor_target, self.critic_target):
            module.requires_grad_(False)
            module.train(False)
        self.actor.optimizer = self.optimizer_class(  # type: ignore[assignment]
            self.actor.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )
        self.critic.optimizer = self.optimizer_class(  # type: ignore[assignment]
            self.critic.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )
        self.workspace = Workspace()
        self._explicit_gradients = False
        self.explicit_gradients = self.explicit_gradients_exact

    def make_input_features(self) -> TDMFeatures | CustomFeatures:
        """A new features extractor on the network inputs (default or the user's)."""
        if not self.custom_features:
            return TDMFeatures(self.input_space, self.max_tau)
        extractor = self.features_extractor_class(
            self.input_space, **self.features_extractor_kwargs
        )
        return CustomFeatures(extractor, self.input_space, self.normalize_images)

    @property
    def explicit_gradients_exact(self) -> bool:
        """Whether the explicit gradients are exact here: ReLU MLPs on the default features."""
        return self.activation_fn is nn.ReLU and not self.custom_features

    @property
    def explicit_gradients(self) -> bool:
        """Updates by explicit gradients (True) or autograd (False); settable to False to
        use autograd anyway, to True only where :attr:`explicit_gradients_exact`."""
        return self._explicit_gradients

    @explicit_gradients.setter
    def explicit_gradients(self, value: bool) -> None:
        if value and not self.explicit_gradients_exact:
            raise ValueError(
                "explicit gradients are exact only for ReLU networks on the default features "
                f"(activation_fn={self.activation_fn.__name__}, custom features extractor: "
                f"{self.custom_features})"
            )
        if value and not self._explicit_gradients:
            init_grads(self.actor)
            init_grads(self.critic)
        self._explicit_gradients = bool(value)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                lr_schedule=self._dummy_schedule,
                max_tau=self.max_tau,
                vectorized=self.vectorized,
                net_arch=self.net_arch,
                activation_fn=self.activation_fn,
                features_extractor_class=(
                    self.features_extractor_class if self.custom_features else None
                ),
                features_extractor_kwargs=self.features_extractor_kwargs,
                normalize_images=self.normalize_images,
                optimizer_class=self.optimizer_class,
                optimizer_kwargs=self.optimizer_kwargs,
                n_critics=self.n_critics,
                reward_dim=self.reward_dim,
            )
        )
        return data

    def features(self, obs: PyTorchObs) -> th.Tensor:
        """Default network input ``concat(observation, desired_goal, tau / max_tau)``
        (what the explicit-gradient path feeds all networks)."""
        assert isinstance(obs, dict)
        return default_features(obs, self.max_tau)

    def forward(self, obs: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self._predict(obs, deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        # TD3-style policies are deterministic; exploration noise is added by the algorithm.
        assert isinstance(observation, dict)
        return self.actor(observation)

    # ------------------------------------------------------------------ TD3 updates
    @th.no_grad()
    def target_q_values(self, next_obs: dict[str, th.Tensor], noise: th.Tensor) -> th.Tensor:
        """``min_k Q_k'(s', pi'(s') + noise)`` of the target networks, (batch, q_dim)."""
        if self.explicit_gradients:
            next_features = self.features(next_obs)
            next_actions = self.actor_target.activations(next_features, self.workspace, "pi'")[-1]
            next_actions = (next_actions + noise).clamp_(-1.0, 1.0)
            q_input = th.cat([next_features, next_actions], dim=1)
            return self.critic_target.q_nets.activations(q_input, self.workspace, "q'")[-1].amin(0)
        next_actions = (self.actor_target(next_obs) + noise).clamp_(-1.0, 1.0)
        return self.critic_target(next_obs, next_actions).amin(0)

    def critic_gradients(
        self, obs: dict[str, th.Tensor], actions: th.Tensor, target_q: th.Tensor
    ) -> float:
        """Critic loss ``sum_k mean (Q_k(s, a) - y)^2`` (TD3's); its gradient goes to the
        critic's ``.grad``.

        :param obs: network inputs (Dict with observation, desired_goal, tau)
        :param actions: actions taken, (batch, action_dim)
        :param target_q: targets ``y``, (batch, q_dim)
        """
        if not self.explicit_gradients:
            self.critic.optimizer.zero_grad()
            loss = (self.critic(obs, actions) - target_q).square().mean(dim=(1, 2)).sum()
            loss.backward()
            return loss.item()
        with th.no_grad():
            q_input = th.cat([self.features(obs), actions], dim=1)
            outputs = self.critic.q_nets.activations(q_input, self.workspace, "q")
            error = outputs[-1] - target_q
            loss = self.n_critics * error.square().mean()
            error.mul_(2.0 / (target_q.shape[0] * target_q.shape[1]))
            self.critic.q_nets.backward(outputs, error, self.workspace)
        return float(loss)

    def actor_gradients(self, obs: dict[str, th.Tensor]) -> float:
        """Actor loss ``-mean sum_j Q_1(s, pi(s))_j``; its gradient goes to the actor's
        ``.grad`` (the critic's are left alone by the explicit path and cleared before
        the next critic update by autograd's)."""
        if not self.explicit_gradients:
            self.actor.optimizer.zero_grad()
            loss = -self.critic.q1_forward(obs, self.actor(obs)).sum(dim=1).mean()
            loss.backward()
            return loss.item()
        with th.no_grad():
            features = self.features(obs)
            actor_outputs = self.actor.activations(features, self.workspace, "pi")
            q_outputs = self.critic.q_nets.activations_one(
                th.cat([features, actor_outputs[-1]], dim=1), 0, self.workspace, "q1"
            )
            q_values = q_outputs[-1]
            grad = th.full_like(q_values, -1.0 / q_values.shape[0])
            input_grad = self.critic.q_nets.input_grad_one(q_outputs, grad, 0, self.workspace)
            self.actor.backward(actor_outputs, input_grad[:, features.shape[1] :], self.workspace)
        return -float(q_values.sum(dim=1).mean())

    @th.no_grad()
    def value(
        self,
        obs: th.Tensor,
        goal: th.Tensor,
        tau: th.Tensor | float | int,
        reduction: str = "sum",
    ) -> th.Tensor:
        """``V(s, g, tau) = min_k Q_k(s, pi(s, g, tau), g, tau)`` (paper Eq. 1), batched.

        :param obs: observations, shape (batch, obs_dim)
        :param goal: goals, shape (batch, goal_dim)
        :param tau: remaining horizons: a scalar, (batch,) or (batch, 1)
        :param reduction: for vectorized TDM, ``"sum"`` of the per-dimension values
            (minus the L1 distance the policy expects to remain), ``"norm"`` (minus the
            Euclidean norm of that vector) or ``"none"`` (the vector itself)
        :return: values, shape (batch,) (or (batch, goal_dim) with ``"none"``)
        """
        obs = obs.to(self.device, th.float32)
        goal = goal.to(self.device, th.float32)
        tau_column = as_tau_column(tau, obs.shape[0], self.device)
        check_tau(tau_column, self.max_tau)
        inputs = {"observation": obs, "desired_goal": goal, TAU_KEY: tau_column}
        q_values = self.critic(inputs, self.actor(inputs)).amin(0)
        if reduction == "sum":
            return q_values.sum(dim=1)
        if reduction == "norm":
            return -q_values.norm(dim=1)
        if reduction == "none":
            return q_values
        raise ValueError(f"reduction must be 'sum', 'norm' or 'none', not {reduction!r}.")

    def set_training_mode(self, mode: bool) -> None:
        """Store the mode flag only for the default networks (no batch norm or dropout,
        so train and eval mode compute the same, and SB3 switches modes twice per env
        step); a custom features extractor is switched as in SB3."""
        if self.custom_features:
            super().set_training_mode(mode)
        else:
            self.training = mode


def _check_policy_kwargs(
    net_arch: list[int] | dict[str, list[int]] | None,
    activation_fn: type[nn.Module],
    features_extractor_class: type[BaseFeaturesExtractor] | None,
    n_critics: int,
    share_features_extractor: bool,
    optimizer_class: type[th.optim.Optimizer],
) -> tuple[list[int], list[int]]:
    """The actor's and the critics' hidden layers; clear errors for bad policy_kwargs."""
    if net_arch is None:
        net_arch = [400, 300]
    if isinstance(net_arch, dict):
        if set(net_arch) != {"pi", "qf"}:
            raise ValueError(
                f"net_arch as a dict needs exactly the keys 'pi' and 'qf', got {net_arch}"
            )
        actor_arch, critic_arch = list(net_arch["pi"]), list(net_arch["qf"])
    else:
        actor_arch = critic_arch = list(net_arch)
    for arch in (actor_arch, critic_arch):
        if not all(isinstance(width, int) and width > 0 for width in arch):
            raise ValueError(f"net_arch layer sizes must be positive integers, got {net_arch}")
    if not (isinstance(activation_fn, type) and issubclass(activation_fn, nn.Module)):
        raise TypeError(
            f"activation_fn must be an nn.Module class (e.g. nn.Tanh), got {activation_fn!r}"
        )
    if features_extractor_class is not None and not (
        isinstance(features_extractor_class, type)
        and issubclass(features_extractor_class, BaseFeaturesExtractor)
    ):
        raise TypeError(
            "features_extractor_class must be a BaseFeaturesExtractor subclass, got "
            f"{features_extractor_class!r}"
        )
    if not (isinstance(optimizer_class, type) and issubclass(optimizer_class, th.optim.Optimizer)):
        raise TypeError(
            f"optimizer_class must be a torch.optim.Optimizer class (e.g. th.optim.SGD), got "
            f"{optimizer_class!r}"
        )
    if not (is_whole_number(n_critics) and n_critics >= 1):
        raise ValueError(f"n_critics must be an integer >= 1, got {n_critics}")
    if share_features_extractor:
        raise ValueError(
            "TDM gives each network its own features extractor (share_features_extractor=False)"
        )
    return actor_arch, critic_arch


MultiInputPolicy = TDMPolicy
