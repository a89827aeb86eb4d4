"""Gradient guards for the differentiable Gauss-Newton solve.

The pose update solves a damped 6N x 6N system; its backward pass can produce huge or NaN gradients
at the flow targets and weights when the system is nearly singular (few valid pixels, points close
to the camera). DeepV2D wraps both inputs of its solve in ``clip_dangerous_gradients``: the forward
pass is the identity, and in the backward pass every NaN and every element whose magnitude exceeds
a small bound is set to zero, so an ill-conditioned edge contributes nothing instead of a spike.
"""

from __future__ import annotations

import torch

DANGEROUS_GRADIENT = 1e-3


class _ClipDangerousGradients(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: torch.Tensor, limit: float) -> torch.Tensor:
        ctx.limit = limit
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        # NaN -> 0 and |g| > limit -> 0 (not clamped to the limit: such a value carries no signal)
        bad = torch.isnan(grad) | (grad.abs() > ctx.limit)
        return torch.where(bad, torch.zeros_like(grad), grad), None


def clip_dangerous_gradients(x: torch.Tensor, limit: float = DANGEROUS_GRADIENT) -> torch.Tensor:
    """Identity forward; backward zeroes NaN gradients and those with ``|g| > limit`` (DeepV2D's rule).

    Args:
        x: any tensor.
        limit: gradient elements above this magnitude are dropped (DeepV2D: 1e-3).

    Returns:
        ``x`` (same values), with the guarded backward.

    Example:
        >>> x = torch.zeros(4, requires_grad=True)
        >>> y = clip_dangerous_gradients(x)
        >>> y.backward(torch.tensor([5e-4, -2e-3, float("nan"), -1e-3]))
        >>> x.grad
        tensor([ 0.0005,  0.0000,  0.0000, -0.0010])
    """
    if not x.requires_grad or not torch.is_grad_enabled():
        return x
    return _ClipDangerousGradients.apply(x, float(limit))
