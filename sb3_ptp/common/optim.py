"""A cheaper ``step()`` for the fused Adam optimizers of TDM's small networks."""

from __future__ import annotations

import torch as th
from torch.optim.optimizer import _global_optimizer_post_hooks, _global_optimizer_pre_hooks


def _is_plain_fused_adam(optimizer: th.optim.Optimizer) -> bool:
    """Whether ``optimizer`` is a fused Adam whose step is exactly one ``_fused_adam_``
    kernel: one parameter group on one device and dtype, no AMSGrad, hooks or extras."""
    if type(optimizer) is not th.optim.Adam or len(optimizer.param_groups) != 1:
        return False
    group = optimizer.param_groups[0]
    params = group["params"]
    options = ("amsgrad", "maximize", "capturable", "differentiable", "decoupled_weight_decay")
    return (
        bool(group.get("fused"))
        and not any(group.get(option) for option in options)
        and not isinstance(group["lr"], th.Tensor)
        and not optimizer._optimizer_step_pre_hooks
        and not optimizer._optimizer_step_post_hooks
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
    if not _is_plain_fused_adam(optimizer):
        optimizer.step()
        return
    group = optimizer.param_groups[0]
    params = group["params"]
    states = [optimizer.state[p] for p in params]
    steps = [state["step"] for state in states]
    beta1, beta2 = group["betas"]
    with th.no_grad():
        th._foreach_add_(steps, 1)
        th._fused_adam_(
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
