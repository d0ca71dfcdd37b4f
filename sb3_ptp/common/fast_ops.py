"""The private torch functions of TDM's fast path, each behind a public fallback.

TDM's updates call four private torch functions (three underscore-prefixed ones and an
``aten`` operator) because, for its small networks, the public routes cost more in
Python than the arithmetic:

- ``torch._fused_adam_`` / ``torch._foreach_add_``: :func:`adam_step`, the fused Adam
  kernel without ``Optimizer.step``'s bookkeeping (fallback: ``optimizer.step()``);
- ``torch._foreach_lerp_``: :func:`polyak_update_`, the target networks' Polyak average in
  one call (fallback: ``Tensor.lerp_`` per tensor);
- ``torch.ops.aten.threshold_backward``: :func:`relu_backward_`, the ReLU derivative in
  place (fallback: ``Tensor.masked_fill_``).

The direct Adam step also reads ``torch.optim.optimizer``'s private lists of global
optimizer hooks, to fall back to ``step()`` whenever a hook is registered (without the
lists, no direct step at all).

Each one is looked up once and checked against its fallback on a small input (the fused
Adam at its first use, as its check's ``Optimizer.step`` imports ``torch._dynamo``, about
2 s a process that never trains need not pay; the others at import); where it is
missing, fails or differs, the module-level handle is ``None`` and the fallback runs (the
results are the same either way; the tests force the fallbacks).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch as th

try:  # the process-wide optimizer hooks (private to torch); without them, no fast Adam
    from torch.optim.optimizer import _global_optimizer_post_hooks, _global_optimizer_pre_hooks
except ImportError:  # pragma: no cover - depends on the torch version
    _global_optimizer_post_hooks = _global_optimizer_pre_hooks = None


def _checked(private: Callable[..., Any] | None, agrees: Callable[[Callable], bool]) -> Any:
    """``private`` if calling ``agrees(private)`` returns True without raising, else None."""
    if private is None:
        return None
    try:
        return private if agrees(private) else None
    except Exception:  # a changed signature or behaviour: use the fallback
        return None


# ----------------------------------------------------------------------- ReLU backward
def _threshold_agrees(op: Callable) -> bool:
    output = th.tensor([0.0, 1.0, 0.0, 2.0])
    grad = th.tensor([1.0, 2.0, -3.0, 4.0])
    return th.equal(op(grad.clone(), output, 0.0, grad_input=grad.clone()), grad * (output > 0))


THRESHOLD_BACKWARD = _checked(
    getattr(getattr(th.ops.aten, "threshold_backward", None), "grad_input", None),
    _threshold_agrees,
)


def relu_backward_(grad: th.Tensor, output: th.Tensor) -> th.Tensor:
    """Zero ``grad`` in place where the ReLU ``output`` is 0 (the ReLU derivative)."""
    if THRESHOLD_BACKWARD is not None:
        return THRESHOLD_BACKWARD(grad, output, 0.0, grad_input=grad)
    return grad.masked_fill_(output <= 0.0, 0.0)


# ----------------------------------------------------------------------- Polyak update
def _lerp_agrees(op: Callable) -> bool:
    targets, sources = [th.zeros(3), th.ones(2)], [th.arange(3.0), th.full((2,), 3.0)]
    op(targets, sources, 0.25)
    return th.equal(targets[0], th.arange(3.0) * 0.25) and th.equal(targets[1], th.full((2,), 1.5))


FOREACH_LERP = _checked(getattr(th, "_foreach_lerp_", None), _lerp_agrees)


def polyak_update_(targets: list[th.Tensor], sources: list[th.Tensor], tau: float) -> None:
    """``target <- target + tau (source - target)`` for every pair, in place, no grad."""
    with th.no_grad():
        if FOREACH_LERP is not None:
            FOREACH_LERP(targets, sources, tau)
            return
        for target, source in zip(targets, sources, strict=True):
            target.lerp_(source, tau)


# -------------------------------------------------------------------------- Adam step
def _fused_adam_call(optimizer: th.optim.Optimizer, fused_adam: Callable) -> None:
    """One Adam step of ``optimizer`` (a plain fused Adam) by the fused kernel itself."""
    group = optimizer.param_groups[0]
    params = group["params"]
    states = [optimizer.state[p] for p in params]
    steps = [state["step"] for state in states]
    beta1, beta2 = group["betas"]
    with th.no_grad():
        th._foreach_add_(steps, 1)
        fused_adam(
            params,
            [p.grad for p in params],
            [state["exp_avg"] for state in states],
            [state["exp_avg_sq"] for state in states],
            [],
            steps,
            amsgrad=False,
            lr=group["lr"],
            beta1=beta1,
            beta2=beta2,
            weight_decay=group["weight_decay"],
            eps=group["eps"],
            maximize=False,
        )


def _fused_adam_agrees(fused_adam: Callable) -> bool:
    def make() -> tuple[th.nn.Parameter, th.optim.Adam]:
        param = th.nn.Parameter(th.linspace(-1.0, 1.0, 6))
        return param, th.optim.Adam([param], lr=0.1, weight_decay=0.01, fused=True)

    (reference, reference_opt), (param, opt) = make(), make()
    for step in range(2):
        reference.grad = th.linspace(0.5, -0.5, 6) * (step + 1)
        param.grad = reference.grad.clone()
        reference_opt.step()
        if step == 0:
            opt.step()  # makes the state
        else:
            _fused_adam_call(opt, fused_adam)
    return th.equal(reference, param) and th.equal(
        reference_opt.state[reference]["exp_avg_sq"], opt.state[param]["exp_avg_sq"]
    )


#: the handle of ``torch._fused_adam_`` once :func:`fused_adam` has checked it (None: the
#: fallback)
_UNCHECKED = object()
FUSED_ADAM: Any = _UNCHECKED


def fused_adam() -> Callable[..., Any] | None:
    """``torch._fused_adam_`` where it agrees with ``Optimizer.step``, else None (checked
    on the first call)."""
    global FUSED_ADAM
    if FUSED_ADAM is _UNCHECKED:
        FUSED_ADAM = _checked(
            getattr(th, "_fused_adam_", None)
            if hasattr(th, "_foreach_add_") and _global_optimizer_pre_hooks is not None
            else None,
            _fused_adam_agrees,
        )
    return FUSED_ADAM


def step_is_wrapped(optimizer: th.optim.Optimizer) -> bool:
    """Whether ``optimizer.step`` is no longer its class's own method (a torch LR
    scheduler wraps it to count the steps; so may a user's hook)."""
    return getattr(optimizer.step, "__func__", None) is not type(optimizer).step


def _is_plain_fused_adam(optimizer: th.optim.Optimizer) -> bool:
    """Whether ``optimizer`` is a fused Adam whose step is exactly one ``_fused_adam_``
    kernel: one parameter group on one device and dtype, no AMSGrad, hooks or extras, and
    its ``step`` not replaced (a torch LR scheduler wraps it to count the steps)."""
    if type(optimizer) is not th.optim.Adam or len(optimizer.param_groups) != 1:
        return False
    if step_is_wrapped(optimizer):
        return False
    group = optimizer.param_groups[0]
    params = group["params"]
    options = ("amsgrad", "maximize", "capturable", "differentiable", "decoupled_weight_decay")
    return (
        bool(group.get("fused"))
        and not any(group.get(option) for option in options)
        and not isinstance(group["lr"], th.Tensor)
        and not getattr(optimizer, "_optimizer_step_pre_hooks", True)
        and not getattr(optimizer, "_optimizer_step_post_hooks", True)
        and not _global_optimizer_pre_hooks
        and not _global_optimizer_post_hooks
        and len({(p.device, p.dtype) for p in params}) == 1
        and all(
            p.grad is not None and not p.grad.is_sparse and "step" in optimizer.state.get(p, {})
            for p in params
        )
    )


def adam_step(optimizer: th.optim.Optimizer) -> None:
    """``optimizer.step()``; for a plain fused Adam (see above) the fused kernel is called
    directly on the optimizer's own state.

    ``Optimizer.step`` spends more time in Python (profiling hooks, grouping the tensors
    by device and dtype) than the kernel needs for these small networks. The update, the
    state and the learning rate (read from the param group, so schedules apply) are
    those of ``step()``; anything else falls back to it.
    """
    kernel = fused_adam()
    if kernel is None or not _is_plain_fused_adam(optimizer):
        optimizer.step()
        return
    _fused_adam_call(optimizer, kernel)
