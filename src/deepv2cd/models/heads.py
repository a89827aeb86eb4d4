"""Depth head (probability volume, soft-argmax), uncertainty head (sigma) and entropy.

The depth head turns a regularised cost volume ``[B, C, D, h, w]`` into one logit per hypothesis,
upsampled bilinearly to the image size; the probability volume is the softmax over D and the depth
its expectation (soft-argmax, Kendall et al. 2017). The uncertainty head (DeepV2cD) runs beside it
on the same volume and gives a confidence ``f`` in [0, 1] per pixel, mapped to
``sigma = s (1 - f) + eps``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .layers import Conv3d, grad_in_layout, norm_layer


def depth_hypotheses(min_depth: float, max_depth: float, bins: int, dtype=torch.float32, device=None):
    """``[D]`` depths linear from ``min_depth`` to ``max_depth`` (both included).

    Example:
        >>> depth_hypotheses(1.0, 4.0, 4)
        tensor([1., 2., 3., 4.])
    """
    return torch.linspace(min_depth, max_depth, bins, dtype=dtype, device=device)


def soft_argmax(logits: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """Expected value of ``values`` under ``softmax(logits)`` over dim 1.

    Args:
        logits: ``[B, D, H, W]``.
        values: ``[D]`` (the depth of each hypothesis).

    Returns:
        ``[B, H, W]``.

    Example:
        >>> one_hot = torch.full((1, 3, 1, 1), -1e4); one_hot[0, 1] = 0
        >>> soft_argmax(one_hot, torch.tensor([1.0, 2.0, 3.0]))
        tensor([[[2.]]])
    """
    # fp32 whatever the network's precision: bf16 keeps 8 bits of mantissa, too few for an
    # expectation over 32 hypotheses that spans 1-80 m
    prob = F.softmax(logits.float(), dim=1)
    return (prob * values.to(prob.dtype).view(1, -1, 1, 1)).sum(1)


def entropy(logits: torch.Tensor) -> torch.Tensor:
    """Shannon entropy ``-sum_d P log P`` (nats) of ``softmax(logits)`` over dim 1, in [0, log D].

    Computed from log-probabilities, so a one-hot volume gives 0 without NaNs.

    Args:
        logits: ``[B, D, H, W]``.

    Returns:
        ``[B, H, W]``.

    Example:
        >>> torch.allclose(entropy(torch.zeros(1, 8, 1, 1)), torch.tensor(math.log(8)))
        True
    """
    log_p = F.log_softmax(logits.float(), dim=1)  # fp32: P log P of small probabilities
    return (-(log_p.exp() * log_p).sum(1)).clamp(0.0, math.log(logits.shape[1]))


def sigma_from_confidence(confidence: torch.Tensor, scale: float, eps: float) -> torch.Tensor:
    """``sigma = s (1 - f) + eps`` (internal depth unit), in ``[eps, s + eps]`` for ``f`` in [0, 1]."""
    return scale * (1.0 - confidence) + eps


class DepthHead(nn.Module):
    """Volume ``[B, C, D, h, w]`` -> logits ``[B, D, H, W]`` at the image size.

    norm + ReLU, two 3x3x3 convs with ReLU, a 1x1x1 conv to one logit per hypothesis, then bilinear
    upsampling of the logits to ``(H, W)`` (half-pixel aligned, as the intrinsics' scaling).

    Example:
        >>> DepthHead(8, 8)(torch.zeros(1, 8, 4, 3, 5), (12, 20)).shape
        torch.Size([1, 4, 12, 20])
    """

    def __init__(self, cin: int, dim: int, norm: str = "batch", momentum: float = 0.1) -> None:
        super().__init__()
        self.norm = norm_layer(norm, cin, 3, momentum)
        self.conv1 = Conv3d(cin, dim, 3, padding=1)
        self.conv2 = Conv3d(dim, dim, 3, padding=1)
        self.logit = Conv3d(dim, 1, 1)

    def forward(self, volume: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        x = self.norm(volume)
        x = F.relu(x, inplace=x is not volume)
        x = F.relu(self.conv2(F.relu(self.conv1(x), inplace=True)), inplace=True)
        # [B, D, h, w]; fp32 from here (softmax over D follows)
        logits = grad_in_layout(self.logit(x))[:, 0].float()
        return F.interpolate(logits, size=size, mode="bilinear", align_corners=False)


class UncertaintyHead(nn.Module):
    """Volume ``[B, C, D, h, w]`` -> confidence ``f`` ``[B, H, W]`` in [0, 1] (the paper's head).

    norm + ReLU, then ``layers`` 3x3x3 convs (ReLU between them), the last one to a single channel;
    its mean over the D hypotheses is the confidence logit at 1/4 resolution, squashed by a sigmoid
    and upsampled bilinearly to ``(H, W)`` (which keeps it in [0, 1]).

    Example:
        >>> f = UncertaintyHead(8, 8)(torch.zeros(1, 8, 4, 3, 5), (12, 20))
        >>> f.shape, bool(((f >= 0) & (f <= 1)).all())
        (torch.Size([1, 12, 20]), True)
    """

    def __init__(self, cin: int, dim: int, layers: int = 4, norm: str = "batch", momentum: float = 0.1) -> None:
        super().__init__()
        if layers < 2:
            raise ValueError(f"layers: expected >= 2, got {layers}")
        self.norm = norm_layer(norm, cin, 3, momentum)
        widths = [cin] + [dim] * (layers - 1) + [1]
        self.convs = nn.ModuleList(Conv3d(a, b, 3, padding=1) for a, b in zip(widths[:-1], widths[1:]))

    def forward(self, volume: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        x = self.norm(volume)
        x = F.relu(x, inplace=x is not volume)
        for i, conv in enumerate(self.convs):
            x = conv(x)
            if i < len(self.convs) - 1:
                x = F.relu(x, inplace=True)
        # collapse the D hypotheses: [B, h, w]; sigma in fp32
        f = torch.sigmoid(grad_in_layout(x)[:, 0].float().mean(1))
        return F.interpolate(f[:, None], size=size, mode="bilinear", align_corners=False)[:, 0]
