"""TensorFlow 1's RMSProp, the optimiser DeepV2D trains with, and DeepV2D's L2 weight terms.

``tf.train.RMSPropOptimizer(lr)`` differs from ``torch.optim.RMSprop`` in two ways that matter at
the start of training: its mean square starts at **one** (PyTorch: zero, which makes the first
steps ``lr / sqrt(1 - decay)`` large), and its epsilon sits **inside** the square root::

    ms  <- decay ms + (1 - decay) g^2                 (ms_0 = 1)
    mom <- momentum mom + lr g / sqrt(ms + eps)
    w   <- w - mom
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn


class TFRMSprop(torch.optim.Optimizer):
    """RMSProp with TensorFlow 1's semantics (defaults: ``tf.train.RMSPropOptimizer``'s).

    Args:
        params: parameters or parameter groups.
        lr: learning rate.
        decay: discount of the mean square (0.9).
        momentum: momentum (0).
        eps: added to the mean square inside the square root (1e-10).

    Example:
        >>> w = torch.nn.Parameter(torch.tensor([1.0]))
        >>> opt = TFRMSprop([w], lr=0.1)
        >>> w.grad = torch.tensor([2.0]); opt.step()
        >>> round(float(w.detach()), 4)  # 1 - 0.1 * 2 / sqrt(0.9 * 1 + 0.1 * 4)
        0.8246
    """

    def __init__(self, params, lr: float = 1e-3, decay: float = 0.9, momentum: float = 0.0, eps: float = 1e-10):
        if lr < 0 or not 0.0 <= decay < 1.0 or momentum < 0 or eps < 0:
            raise ValueError(f"TFRMSprop: bad settings lr={lr}, decay={decay}, momentum={momentum}, eps={eps}")
        super().__init__(params, {"lr": lr, "decay": decay, "momentum": momentum, "eps": eps})

    @torch.no_grad()
    def step(self, closure=None):
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            lr, decay, momentum, eps = group["lr"], group["decay"], group["momentum"], group["eps"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                state = self.state[p]
                if not state:
                    state["ms"] = torch.ones_like(p)  # TF's rms slot starts at one
                    state["mom"] = torch.zeros_like(p)
                elif "ms" not in state:
                    raise ValueError(f"TFRMSprop: the optimiser state holds {sorted(state)}, not TFRMSprop's "
                                     "(a checkpoint of another optimiser?); resume with the run's own optimizer")
                ms, mom = state["ms"], state["mom"]
                g = p.grad
                ms.mul_(decay).addcmul_(g, g, value=1.0 - decay)
                mom.mul_(momentum).addcdiv_(g, (ms + eps).sqrt(), value=lr)
                p.sub_(mom)
        return loss


# DeepV2D's slim.l2_regularizer scales: the residual-flow network, every other conv
L2_FLOW = 5e-4
L2_OTHER = 5e-5


def l2_weight_terms(model: nn.Module, flow_scale: float = L2_FLOW, other_scale: float = L2_OTHER,
                    modules: Iterable[nn.Module] | None = None) -> torch.Tensor:
    """``sum 0.5 * scale * |W|^2`` over the conv kernels (not biases, not norms) of DeepV2cD.

    The residual-flow network's kernels get ``flow_scale``, every other conv's ``other_scale``
    (``tf.contrib.layers.l2_regularizer(scale)(W) = scale * sum(W^2) / 2``). ``modules``
    restricts the sum to some parts (e.g. the motion network in a motion stage).
    """
    flow = getattr(getattr(model, "motion", None), "flownet", None)
    flow_ids = {id(m) for m in flow.modules()} if flow is not None else set()
    parts = list(modules) if modules is not None else [model]
    total = None
    for part in parts:
        for m in part.modules():
            if isinstance(m, (nn.Conv2d, nn.Conv3d, nn.ConvTranspose2d)):
                scale = flow_scale if id(m) in flow_ids else other_scale
                term = 0.5 * scale * m.weight.pow(2).sum()
                total = term if total is None else total + term
    if total is None:
        return torch.zeros(())
    return total
