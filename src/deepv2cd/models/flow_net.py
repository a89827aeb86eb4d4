"""Residual-flow network: a 5-level U-Net on (keyframe features, warped frame-j features).

Encoder: five stride-2 convs (kernels 7, 5, 3, 3, 3), each followed by a stride-1 conv of the same
kernel. Decoder: transposed convs back up, each concatenated with the encoder map of its size and
fused by a 3x3 conv; the last upsampling returns to the input (1/4 image) resolution without a
skip. Two 3x3 heads give the residual flow R (2 channels) and the confidence logits (2 channels,
a sigmoid makes them the Gauss-Newton weights W). All convs are followed by ReLU, no normalisation
(as in DeepV2D).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .config import ModelConfig
from .layers import he_init


def _crop_to(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Crop the 2x-upsampled ``x`` to ``ref``'s size (encoder maps have ``ceil(n / 2)`` cells)."""
    return x[..., : ref.shape[-2], : ref.shape[-1]]


class ResidualFlowNet(nn.Module):
    """``[B, 2C, h, w]`` -> ``(flow [B, 2, h, w], weight_logits [B, 2, h, w])``.

    Example:
        >>> net = ResidualFlowNet(ModelConfig.preset("cpu"), in_dim=64)
        >>> flow, logit = net(torch.zeros(2, 64, 16, 48))
        >>> flow.shape, logit.shape
        (torch.Size([2, 2, 16, 48]), torch.Size([2, 2, 16, 48]))
    """

    def __init__(self, cfg: ModelConfig, in_dim: int) -> None:
        super().__init__()
        dims, kernels = cfg.flow_dims, cfg.flow_kernels
        self.down = nn.ModuleList()
        self.same = nn.ModuleList()
        cin = in_dim
        for dim, k in zip(dims, kernels):
            self.down.append(nn.Conv2d(cin, dim, k, stride=2, padding=k // 2))
            self.same.append(nn.Conv2d(dim, dim, k, padding=k // 2))
            cin = dim
        # decoder levels 5 -> 2 (with skips), then level 1 back to the input resolution
        self.up = nn.ModuleList()
        self.fuse = nn.ModuleList()
        for i in range(len(dims) - 1, 0, -1):
            self.up.append(nn.ConvTranspose2d(cin, dims[i - 1], 3, stride=2, padding=1, output_padding=1))
            self.fuse.append(nn.Conv2d(2 * dims[i - 1], dims[i - 1], 3, padding=1))
            cin = dims[i - 1]
        self.up_last = nn.ConvTranspose2d(cin, dims[0], 3, stride=2, padding=1, output_padding=1)
        self.fuse_last = nn.Conv2d(dims[0], dims[0], 3, padding=1)
        self.flow = nn.Conv2d(dims[0], 2, 3, padding=1)
        self.weight = nn.Conv2d(dims[0], 2, 3, padding=1)
        he_init(self)
        # the heads start small: residual flow near 0 and confidences near 0.5
        for head in (self.flow, self.weight):
            nn.init.normal_(head.weight, std=1e-3)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        size = x.shape[-2:]
        skips = []
        for down, same in zip(self.down, self.same):
            x = F.relu(same(F.relu(down(x))))
            skips.append(x)
        for up, fuse, skip in zip(self.up, self.fuse, reversed(skips[:-1])):
            x = _crop_to(F.relu(up(x)), skip)
            x = F.relu(fuse(torch.cat([x, skip], dim=1)))
        x = F.relu(self.up_last(x))[..., : size[0], : size[1]]
        x = F.relu(self.fuse_last(x))
        return self.flow(x), self.weight(x)
