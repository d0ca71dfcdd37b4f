"""The private torch functions of TDM's fast path agree with their public fallbacks, and
a full TDM update comes out the same with the fallbacks forced."""

from __future__ import annotations

import contextlib
import warnings
from typing import Any
from unittest import mock

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import gym_ptp  # noqa: F401  (registers the ids)
from sb3_ptp.common import fast_ops
from sb3_ptp.common.fast_ops import adam_step, polyak_update_, relu_backward_
from sb3_ptp.tdm import TDM

FALLBACKS = {
    "THRESHOLD_BACKWARD": None,
    "FOREACH_LERP": None,
    "FUSED_ADAM": None,
}


def fallbacks_forced(forced: bool) -> Any:
    """A context in which every private function is treated as missing (if ``forced``)."""
    return mock.patch.multiple(fast_ops, **FALLBACKS) if forced else contextlib.nullcontext()


def test_every_private_function_is_found_on_this_torch() -> None:
    """On the pinned torch the fast path is the one taken (else the fallbacks only)."""
    for name in ("THRESHOLD_BACKWARD", "FOREACH_LERP"):
        assert getattr(fast_ops, name) is not None, name
    assert fast_ops.fused_adam() is not None and fast_ops.FUSED_ADAM is fast_ops.fused_adam()


def wrong(*args: Any, **kwargs: Any) -> Any:
    """A private function whose behaviour changed: it returns garbage."""
    for arg in args:
        if isinstance(arg, list):
            for tensor in arg:
                if isinstance(tensor, th.Tensor):
                    tensor.add_(1.0)
    return th.full((4,), 7.0)


def changed(*args: Any, **kwargs: Any) -> Any:
    """A private function whose signature changed: it raises."""
    raise TypeError("unexpected keyword argument")


@pytest.mark.parametrize("private", [wrong, changed])
@pytest.mark.parametrize(
    "agrees", [fast_ops._threshold_agrees, fast_ops._lerp_agrees, fast_ops._fused_adam_agrees]
)
def test_a_changed_private_function_is_replaced_by_its_fallback(private: Any, agrees: Any) -> None:
    """The import-time check turns down a private function that gives another result or
    raises (the handle becomes None, so the public fallback runs), and keeps the real one."""
    assert fast_ops._checked(private, agrees) is None
    assert fast_ops._checked(None, agrees) is None
    real = {
        fast_ops._threshold_agrees: th.ops.aten.threshold_backward.grad_input,
        fast_ops._lerp_agrees: th._foreach_lerp_,
        fast_ops._fused_adam_agrees: th._fused_adam_,
    }[agrees]
    assert fast_ops._checked(real, agrees) is real


def make_adam() -> tuple[list[th.nn.Parameter], th.optim.Adam]:
    th.manual_seed(0)
    params = [th.nn.Parameter(th.randn(2, 40, 30)), th.nn.Parameter(th.randn(30))]
    return params, th.optim.Adam(params, lr=1e-3, weight_decay=1e-2, fused=True)


def refuse(*args: Any, **kwargs: Any) -> None:
    raise AssertionError("adam_step fell back to step()")


def test_adam_step_matches_optimizer_step() -> None:
    """The direct fused-Adam step gives bit-identical parameters and state, follows the
    learning rate of the param group, and never calls ``step()`` once the state exists."""
    reference, reference_opt = make_adam()
    params, opt = make_adam()
    for step in range(12):
        grads = [th.randn_like(p) for p in params]
        for p, q, grad in zip(reference, params, grads, strict=True):
            p.grad, q.grad = grad.clone(), grad.clone()
        if step == 6:
            for optimizer in (reference_opt, opt):
                optimizer.param_groups[0]["lr"] = 3e-4
        reference_opt.step()
        if step == 0:
            adam_step(opt)  # no state yet: the plain step makes it
        else:
            with mock.patch.object(th.optim.Adam, "step", refuse):
                adam_step(opt)
        for p, q in zip(reference, params, strict=True):
            assert th.equal(p, q)
            for key in ("step", "exp_avg", "exp_avg_sq"):
                assert th.equal(reference_opt.state[p][key], opt.state[q][key])


def test_adam_step_falls_back_where_it_must() -> None:
    params, _ = make_adam()
    amsgrad = th.optim.Adam(params, lr=1e-3, amsgrad=True)
    for p in params:
        p.grad = th.ones_like(p)
    adam_step(amsgrad)  # not fused: plain step()
    assert "max_exp_avg_sq" in amsgrad.state[params[0]]
    with mock.patch.object(fast_ops, "FUSED_ADAM", None):
        params, opt = make_adam()
        for p in params:
            p.grad = th.ones_like(p)
        adam_step(opt)
        adam_step(opt)
        assert int(opt.state[params[0]]["step"]) == 2


def test_torch_lr_scheduler_sees_every_step_without_warning() -> None:
    """A scheduler wraps ``step`` to count calls: the fast path steps aside for it."""
    params, opt = make_adam()
    scheduler = th.optim.lr_scheduler.StepLR(opt, step_size=2, gamma=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(4):
            for p in params:
                p.grad = th.ones_like(p)
            adam_step(opt)
            scheduler.step()
    assert opt.param_groups[0]["lr"] == pytest.approx(1e-3 * 0.25)


def test_polyak_and_relu_backward_fallbacks_are_identical() -> None:
    th.manual_seed(1)
    sources = [th.randn(3, 4), th.randn(7)]
    results = []
    for forced in (False, True):
        targets = [th.zeros(3, 4), th.ones(7)]
        with fallbacks_forced(forced):
            polyak_update_(targets, sources, 0.005)
        results.append(targets)
    for fast, plain in zip(*results, strict=True):
        assert th.equal(fast, plain)
    output = th.relu(th.randn(64, 32))
    grad = th.randn(64, 32)
    fast = relu_backward_(grad.clone(), output)
    with mock.patch.object(fast_ops, "THRESHOLD_BACKWARD", None):
        plain = relu_backward_(grad.clone(), output)
    assert th.equal(fast, plain)
    assert th.equal(fast, grad * (output > 0))


def train_once(model: TDM, forced_fallbacks: bool) -> list[th.Tensor]:
    """Parameters after 6 updates from the model's current state (restored afterwards)."""
    state = {key: value.clone() for key, value in model.policy.state_dict().items()}
    optimizers = [model.actor.optimizer, model.critic.optimizer]
    optimizer_states = [
        {k: {n: t.clone() for n, t in v.items()} for k, v in opt.state.items()}
        for opt in optimizers
    ]
    n_updates = model._n_updates  # the actor's delayed updates follow this count
    th.manual_seed(3)
    np.random.seed(3)  # the buffer's draws
    with fallbacks_forced(forced_fallbacks):
        model.train(gradient_steps=6, batch_size=64)
    result = [p.detach().clone() for p in model.policy.parameters()]
    model.policy.load_state_dict(state)
    model._n_updates = n_updates
    for opt, saved in zip(optimizers, optimizer_states, strict=True):
        for param, values in saved.items():
            opt.state[param] = values
    return result


def test_tdm_updates_identical_with_fallbacks_forced() -> None:
    model = TDM(
        "MultiInputPolicy",
        gym.make("ptp/PointmassUWall-v0"),
        max_tau=5,
        policy_kwargs=dict(net_arch=[32, 32]),
        # no goals from the env's own generator: the draws repeat from the numpy seed
        relabel_ratios=dict(rollout=0.2, env=0.0, buffer=0.3, future=0.5),
        buffer_size=2000,
        learning_starts=200,
        seed=0,
    )
    model.learn(400)  # fills the buffer and makes the optimizer states
    fast = train_once(model, forced_fallbacks=False)
    plain = train_once(model, forced_fallbacks=True)
    for a, b in zip(fast, plain, strict=True):
        assert th.equal(a, b)
