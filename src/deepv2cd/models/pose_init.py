"""Pose initialisation: a generic (SfMLearner-style) CNN regressing the keyframe-to-frame-j motion.

Each pair (keyframe, frame j) is stacked into 6 channels at half resolution; stride-2 stages
(7x7, then 3x3 convs, with factorised 1x7/7x1 and 1x5/5x1 refinements on the first two) shrink it
64x; the last map is average-pooled to ``pose_grid`` and read by a conv covering the whole grid
(DeepV2D's "valid" conv over its 2 x 9 map at 192 x 1088), then a 1x1 conv gives 6 numbers scaled
by ``pose_scale`` (0.01): a tangent vector ``[v, w]``, so ``g_j = exp(xi_j)`` (keyframe identity).
Pairwise, so any N works. With ``pose_stack_frames`` (DeepV2D's KITTI model) the CNN reads all N
frames stacked (3 N channels) and its last conv gives the ``6 (N - 1)`` numbers at once; N is then
fixed to ``frames``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..geometry import se3_exp
from .config import ModelConfig
from .layers import he_init
from .precision import fast_layout_2d


def _conv(cin: int, cout: int, kernel: tuple[int, int], stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, kernel, stride=stride, padding=(kernel[0] // 2, kernel[1] // 2))


class PoseRegressor(nn.Module):
    """Images ``[B, N, 3, H, W]`` in [-1, 1] -> initial poses ``[B, N, 4, 4]`` (keyframe identity).

    Example:
        >>> cfg = ModelConfig.preset("cpu")
        >>> poses = PoseRegressor(cfg)(torch.zeros(1, 3, 3, 64, 192))
        >>> poses.shape, torch.equal(poses[0, 0], torch.eye(4))
        (torch.Size([1, 3, 4, 4]), True)
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        dims = cfg.pose_dims
        layers: list[nn.Module] = []
        self.stack = cfg.pose_stack_frames
        self.frames = cfg.frames
        cin = 3 * cfg.frames if self.stack else 6
        for stage, dim in enumerate(dims):
            layers.append(_conv(cin, dim, (7, 7) if stage == 0 else (3, 3), stride=2))
            if stage == 0:
                layers += [_conv(dim, dim, (1, 7)), _conv(dim, dim, (7, 1))]
            elif stage == 1:
                layers += [_conv(dim, dim, (1, 5)), _conv(dim, dim, (5, 1))]
            elif stage < len(dims) - 1:
                layers.append(_conv(dim, dim, (3, 3)))
            cin = dim
        self.convs = nn.ModuleList(layers)
        self.grid = tuple(cfg.pose_grid)
        self.fc = nn.Conv2d(cin, cfg.pose_fc_dim, self.grid)
        self.out = nn.Conv2d(cfg.pose_fc_dim, 6 * (cfg.frames - 1) if self.stack else 6, 1)
        self.scale = cfg.pose_scale
        he_init(self)
        # the last layer starts near zero: the first initial poses are close to the identity
        nn.init.normal_(self.out.weight, std=1e-3)

    def tangents(self, images: torch.Tensor) -> torch.Tensor:
        """``[B, N-1, 6]`` tangent vectors ``xi_j`` of frames 1..N-1 relative to the keyframe."""
        B, N, C, H, W = images.shape
        if self.stack:
            if N != self.frames:
                raise ValueError(f"images: pose_stack_frames needs exactly frames = {self.frames} frames, got {N}")
            x = images.reshape(B, N * C, H, W)  # keyframe first, then the others
        else:
            key = images[:, :1].expand(B, N - 1, C, H, W)
            x = torch.cat([key, images[:, 1:]], dim=2).reshape(B * (N - 1), 2 * C, H, W)
        x = fast_layout_2d(F.avg_pool2d(x, 2, ceil_mode=True))  # half resolution (area resize)
        for conv in self.convs:
            x = F.relu(conv(x))
        x = F.adaptive_avg_pool2d(x, self.grid)
        xi = self.out(F.relu(self.fc(x))).view(B, N - 1, 6)
        return self.scale * xi.to(images.dtype)  # poses in the input's precision (fp32), not bf16

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        B, N = images.shape[:2]
        xi = self.tangents(images)
        eye = torch.eye(4, dtype=xi.dtype, device=xi.device).expand(B, 1, 4, 4)
        return torch.cat([eye, se3_exp(xi)], dim=1)
