"""A Manydepth-style two-frame network (Watson et al., CVPR 2021) for speed comparisons only.

Written from the paper's description with random weights: what its test-time forward costs at a
given size, not a reimplementation of its training. The forward of one keyframe with one previous
frame runs

- the pose network: a ResNet-18 on both frames stacked (6 channels) and a small pose decoder;
- the matching encoder: ResNet-18's stem and first stage on both frames (64 features at 1/4), a
  plane-sweep cost volume over ``bins`` inverse-depth hypotheses (mean absolute feature difference
  of the previous frame warped into the keyframe), concatenated with the keyframe's features and
  reduced by a 3x3 conv, then ResNet-18's stages 2-4;
- a Monodepth2 depth decoder (nearest upsampling, 3x3 conv + ELU blocks with skips) with a
  disparity head at each of the 4 scales.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from deepv2cd.geometry import reproject, sample, scale_intrinsics, se3_exp


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.down = (nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))
                     if stride != 1 or cin != cout else nn.Identity())

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(y)) + self.down(x))


def stage(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(BasicBlock(cin, cout, stride), BasicBlock(cout, cout))


class ResNet18(nn.Module):
    """ResNet-18 features at 1/2, 1/4, 1/8, 1/16, 1/32 (64, 64, 128, 256, 512 channels)."""

    def __init__(self, in_channels: int = 3) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.layer1, self.layer2 = stage(64, 64, 1), stage(64, 128, 2)
        self.layer3, self.layer4 = stage(128, 256, 2), stage(256, 512, 2)

    def stem(self, x):
        f0 = F.relu(self.bn1(self.conv1(x)))
        return f0, self.layer1(F.max_pool2d(f0, 3, 2, 1))

    def forward(self, x):
        f0, f1 = self.stem(x)
        f2 = self.layer2(f1)
        f3 = self.layer3(f2)
        return [f0, f1, f2, f3, self.layer4(f3)]


class DepthDecoder(nn.Module):
    def __init__(self, enc=(64, 64, 128, 256, 512), dec=(16, 32, 64, 128, 256)) -> None:
        super().__init__()
        self.up0, self.up1, self.disp = nn.ModuleList(), nn.ModuleList(), nn.ModuleList()
        for i in range(4, -1, -1):
            cin = enc[-1] if i == 4 else dec[i + 1]
            self.up0.append(nn.Conv2d(cin, dec[i], 3, 1, 1))
            self.up1.append(nn.Conv2d(dec[i] + (enc[i - 1] if i > 0 else 0), dec[i], 3, 1, 1))
        self.disp = nn.ModuleList(nn.Conv2d(dec[i], 1, 3, 1, 1) for i in range(4))

    def forward(self, feats):
        x, outs = feats[-1], []
        for k, i in enumerate(range(4, -1, -1)):
            x = F.interpolate(F.elu(self.up0[k](x)), scale_factor=2, mode="nearest")
            if i > 0:
                x = torch.cat([x, feats[i - 1]], 1)
            x = F.elu(self.up1[k](x))
            if i < 4:
                outs.append(torch.sigmoid(self.disp[i](x)))
        return outs


class ManydepthLike(nn.Module):
    def __init__(self, bins: int = 96, min_depth: float = 0.1, max_depth: float = 100.0) -> None:
        super().__init__()
        self.pose_encoder = ResNet18(6)
        self.pose_decoder = nn.Sequential(nn.Conv2d(512, 256, 1), nn.ReLU(), nn.Conv2d(256, 256, 3, 1, 1), nn.ReLU(),
                                          nn.Conv2d(256, 256, 3, 1, 1), nn.ReLU(), nn.Conv2d(256, 6, 1))
        self.encoder = ResNet18(3)
        self.reduce = nn.Sequential(nn.Conv2d(bins + 64, 64, 3, 1, 1), nn.ReLU())
        self.decoder = DepthDecoder()
        inv = torch.linspace(1.0 / max_depth, 1.0 / min_depth, bins)
        self.register_buffer("depths", 1.0 / inv, persistent=False)

    def forward(self, key: torch.Tensor, previous: torch.Tensor, intrinsics: torch.Tensor):
        """key, previous ``[B, 3, H, W]`` in [0, 1]; intrinsics ``[B, 4]``. Returns disparities and the pose."""
        B = key.shape[0]
        pose_feat = self.pose_encoder(torch.cat([previous, key], 1))[-1]
        xi = 0.01 * self.pose_decoder(pose_feat).mean((2, 3))
        T = se3_exp(xi)  # keyframe -> previous
        f0, f_key = self.encoder.stem(key)
        _, f_prev = self.encoder.stem(previous)
        h, w = f_key.shape[-2:]
        K4 = scale_intrinsics(intrinsics, 0.25)
        D = self.depths.shape[0]
        planes = self.depths.view(1, D, 1, 1).expand(B, D, h, w).reshape(B * D, h, w)
        coords = reproject(planes, T.repeat_interleave(D, 0), K4.repeat_interleave(D, 0))
        warped = sample(f_prev.repeat_interleave(D, 0), coords).view(B, D, -1, h, w)
        cost = (warped - f_key[:, None]).abs().mean(2)  # [B, D, h, w]
        x = self.reduce(torch.cat([cost, f_key], 1))
        f2 = self.encoder.layer2(x)
        f3 = self.encoder.layer3(f2)
        feats = [f0, x, f2, f3, self.encoder.layer4(f3)]
        return self.decoder(feats), T
