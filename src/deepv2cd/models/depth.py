"""Depth network: keyframe depth, probability volumes and learned uncertainty from images and poses.

    features  F_i = encoder(I_i)                        [B, N, L, H/4, W/4]   (2D hourglasses)
    volume    C_j = [F_key, Phi(F_j, Psi_kj(x, z_d))]   [B, N-1, 2L, D, H/4, W/4]
    matching  C   = mean_j res3d(conv1x1(C_j))          [B, C, D, H/4, W/4]   (volume_mode "avg")
          or  C   = res3d(conv3x3x3([F_key, Phi(F_1), .., Phi(F_N-1)]))      (volume_mode "concat")
    regularise with stacked 3D hourglasses; after each one a depth head gives logits [B, D, H, W],
    P = softmax_D(logits), Z = sum_d P(z_d) z_d (soft-argmax); beside the last head the uncertainty
    head gives f and sigma = s (1 - f) + eps; the entropy of the last P is the baseline uncertainty.

Everything runs in the internal depth unit (metres * depth_scale).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .._checks import check_intrinsics, check_shape
from ..geometry import scale_intrinsics
from ..geometry._precision import geometry_dtype
from .config import ModelConfig
from .cost_volume import pairwise_cost_volume, plane_sweep
from .heads import DepthHead, UncertaintyHead, depth_hypotheses, entropy, sigma_from_confidence, soft_argmax
from .layers import Conv3d, Hourglass, PreActConv, Stem, channels_last_format, preact_pair
from .outputs import DepthOutput
from .precision import fast_layout_2d


def _volume_format(volume: torch.Tensor) -> tuple[torch.dtype, torch.memory_format]:
    """dtype and memory format the 3D network's convolutions run fastest in (see :func:`_volume_layout`)."""
    if torch.is_autocast_enabled(volume.device.type) and volume.is_floating_point():
        return torch.get_autocast_dtype(volume.device.type), torch.channels_last_3d
    return volume.dtype, torch.contiguous_format


class _MeanOverPairs(torch.autograd.Function):
    """``[B * E, C, D, h, w]`` -> the mean over the E pairs ``[B, C, D, h, w]``, in the input's layout.

    Forward: a sum of slices (a reduction over the pair dimension of a channels-last volume is a
    strided pass several times slower than E - 1 element-wise additions). Backward: the gradient
    broadcast to every pair, written once in the input's layout (the slices' own backward would
    build E zero-filled default-layout volumes and sum them).
    """

    @staticmethod
    def forward(ctx, v: torch.Tensor, batch: int, pairs: int) -> torch.Tensor:
        ctx.pairs, ctx.shape = pairs, v.shape
        ctx.memory_format = channels_last_format(v) or torch.contiguous_format
        grouped = v.unflatten(0, (batch, pairs))
        total = grouped[:, 0].clone()
        for e in range(1, pairs):
            total += grouped[:, e]
        return total / pairs

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        batch, pairs = grad.shape[0], ctx.pairs
        out = torch.empty(ctx.shape, dtype=grad.dtype, device=grad.device, memory_format=ctx.memory_format)
        out.unflatten(0, (batch, pairs)).copy_((grad / pairs).unsqueeze(1).expand(batch, pairs, *grad.shape[1:]))
        return out, None, None


def _mean_over_pairs(v: torch.Tensor, batch: int, pairs: int) -> torch.Tensor:
    """``[B * E, C, D, h, w]`` -> the mean over the E pairs ``[B, C, D, h, w]`` (:class:`_MeanOverPairs`)."""
    return _MeanOverPairs.apply(v, batch, pairs)


def _volume_layout(volume: torch.Tensor) -> torch.Tensor:
    """The 3D network's input in the layout its convolutions run fastest in.

    Under bf16 autocast: bf16, channels-last (oneDNN's native 3D layout; 2-3x faster than the
    default layout and no reorder per convolution). In fp32: unchanged (the CPU's 2D path for
    small volumes needs the default layout).
    """
    dtype, layout = _volume_format(volume)
    return volume.to(dtype=dtype, memory_format=layout)


class DepthEncoder(nn.Module):
    """Images ``[B, 3, H, W]`` in [-1, 1] -> features ``[B, L, H/4, W/4]``.

    Residual stem to 1/4 resolution, ``hg2d_count`` stacked 2D hourglasses and a 1x1 conv to L.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        norm, mom = cfg.depth_norm, cfg.bn_momentum
        self.stem = Stem(cfg.depth_stem_dim, cfg.depth_stem_blocks, cfg.depth_encoder_dim,
                         cfg.depth_encoder_blocks, norm, mom)
        self.hourglasses = nn.Sequential(*[
            Hourglass(cfg.depth_encoder_dim, cfg.hg2d_levels, cfg.hg2d_expand, 2, norm, mom)
            for _ in range(cfg.hg2d_count)
        ])
        self.embed = nn.Conv2d(cfg.depth_encoder_dim, cfg.feature_dim, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.embed(self.hourglasses(self.stem(x)))


class DepthNetwork(nn.Module):
    """The depth network of DeepV2cD: DeepV2D's stereo network (average pooling over the pairs or
    concatenated views, ``volume_mode``) plus the uncertainty head.

    Args:
        cfg: the model configuration.

    Example:
        >>> cfg = ModelConfig.preset("cpu").replace(height=32, width=64)
        >>> net = DepthNetwork(cfg).eval()
        >>> out = net(torch.rand(1, 3, 3, 32, 64) * 255, torch.eye(4).repeat(1, 3, 1, 1),
        ...           torch.tensor([[40.0, 40.0, 31.5, 15.5]]))
        >>> out.depth.shape, len(out.depths)
        (torch.Size([1, 32, 64]), 2)
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        norm, mom = cfg.depth_norm, cfg.bn_momentum
        self.encoder = DepthEncoder(cfg)
        if cfg.volume_mode == "avg":
            self.pair_embed = Conv3d(2 * cfg.feature_dim, cfg.volume_dim, 1)
        else:  # DeepV2D's KITTI network: one 3x3x3 conv (no norm) on all N views' features
            self.views_embed = Conv3d(cfg.frames * cfg.feature_dim, cfg.volume_dim, 3, padding=1)
        self.pair_conv1 = PreActConv(cfg.volume_dim, cfg.volume_dim, 3, norm, momentum=mom)
        self.pair_conv2 = PreActConv(cfg.volume_dim, cfg.volume_dim, 3, norm, momentum=mom)
        self.hourglasses = nn.ModuleList(
            Hourglass(cfg.volume_dim, cfg.hg3d_levels, cfg.hg3d_expand, 3, norm, mom) for _ in range(cfg.hg3d_count)
        )
        self.heads = nn.ModuleList(DepthHead(cfg.volume_dim, cfg.head_dim, norm, mom) for _ in range(cfg.hg3d_count))
        self.uncertainty = (
            UncertaintyHead(cfg.volume_dim, cfg.uncertainty_dim, cfg.uncertainty_layers, norm, mom)
            if cfg.uncertainty_head else None
        )
        values = depth_hypotheses(cfg.min_depth, cfg.max_depth, cfg.depth_bins) * cfg.depth_scale
        self.register_buffer("depth_values", values, persistent=False)

    def _embedded_pairs(self, feats: torch.Tensor, poses: torch.Tensor, K4: torch.Tensor) -> torch.Tensor:
        """``pair_embed([F_key, Phi(F_j, Psi_kj(x, z_d))])`` for every pair, without the 2L-channel volume.

        The 1x1x1 embedding is linear in the channels and bilinear sampling is linear in the
        values, so the two commute: ``W [F_key, Phi(F_j)] + b = (W_key F_key + b) + Phi(W_j F_j)``.
        Embedding the 2D maps first and sampling C instead of 2L channels gives the same volume
        (up to rounding) without building, concatenating and convolving the 2L-channel one, and
        the result is written once, in the 3D network's layout (:func:`_volume_layout`).
        """
        B, N, L, h, w = feats.shape
        weight, bias = self.pair_embed.weight[:, :, 0], self.pair_embed.bias  # [C, 2L, 1, 1]
        key = F.conv2d(feats[:, 0], weight[:, :L], bias)  # [B, C, h, w]
        others = F.conv2d(feats[:, 1:].flatten(0, 1), weight[:, L:]).view(B, N - 1, -1, h, w)
        others = torch.cat([others[:, :1], others], dim=1)  # plane_sweep samples frames 1..N-1
        warped = plane_sweep(others, poses, K4, self.depth_values)  # [B, N-1, C, D, h, w], fp32
        key = key.to(warped.dtype)[:, None, :, None].expand_as(warped)
        dtype, layout = _volume_format(warped)
        needs_grad = torch.is_grad_enabled() and (warped.requires_grad or key.requires_grad)
        if layout is torch.channels_last_3d and not needs_grad:
            # one pass: the sum, the cast and the layout change together, written where the convs read
            E, C, D = warped.shape[1:4]
            out = torch.empty(B * E, D, h, w, C, dtype=dtype, device=warped.device)
            torch.add(warped.flatten(0, 1).permute(0, 2, 3, 4, 1), key.flatten(0, 1).permute(0, 2, 3, 4, 1),
                      out=out)
            return out.permute(0, 4, 1, 2, 3)
        return _volume_layout((warped + key).flatten(0, 1))

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """Features ``[B, N, L, H/4, W/4]`` of every frame of ``images [B, N, 3, H, W]`` (0-255).

        They do not depend on the poses: coupled inference computes them once per clip.
        """
        B, N, _, H, W = images.shape
        feats = self.encoder(fast_layout_2d(2.0 * images.reshape(B * N, 3, H, W) / 255.0 - 1.0))
        return feats.contiguous().view(B, N, *feats.shape[1:])

    def forward(self, images: torch.Tensor, poses: torch.Tensor, intrinsics: torch.Tensor,
                features: torch.Tensor | None = None, intermediate: bool = True,
                uncertainty: bool = True) -> DepthOutput:
        """Run the depth network.

        Args:
            images: ``[B, N, 3, H, W]`` float in [0, 255], keyframe first, N >= 2.
            poses: ``[B, N, 4, 4]`` world-to-camera poses, translation in the internal unit.
            intrinsics: ``[B, 4]`` at the images' resolution.
            features: ``[B, N, L, H/4, W/4]`` from :meth:`encode` (computed here when None).
            intermediate: run every depth head (training supervises them all); False runs only
                the last one, which is all inference reads.
            uncertainty: run the uncertainty head and the entropy; False leaves ``confidence``,
                ``sigma`` and ``entropy`` None (coupled inference reads them from its last
                iteration only).

        Returns:
            :class:`DepthOutput` (internal unit).
        """
        check_shape("images", images, ["B", "N", 3, "H", "W"])
        B, N, _, H, W = images.shape
        if N < 2:
            raise ValueError(f"images: the depth network needs at least 2 frames, got {N}")
        check_shape("poses", poses, [B, N, 4, 4])
        check_intrinsics("intrinsics", intrinsics)
        check_shape("intrinsics", intrinsics, [B, 4])

        feats = self.encode(images) if features is None else features
        check_shape("features", feats, [B, N, self.cfg.feature_dim, H // 4, W // 4])

        K4 = scale_intrinsics(intrinsics.to(geometry_dtype(feats.dtype)), 0.25)  # fp32 geometry beside bf16 features
        if self.cfg.volume_mode == "avg":
            v = self._embedded_pairs(feats, poses, K4)  # [B (N-1), C, D, h, w]
            r = preact_pair(self.pair_conv1, self.pair_conv2, v)
            r += v
            v = _mean_over_pairs(r, B, N - 1)  # view pooling: any N, order-free
        else:
            if N != self.cfg.frames:
                raise ValueError(f"images: volume_mode 'concat' needs exactly frames = {self.cfg.frames} frames, "
                                 f"got {N}")
            volume = pairwise_cost_volume(feats, poses, K4, self.depth_values)  # [B, N-1, 2L, D, h, w]
            L = feats.shape[2]
            # [F_key, Phi(F_1), ..., Phi(F_N-1)]: N L channels, frame-major (DeepV2D's backproject_cat)
            views = torch.cat([volume[:, 0, :L], volume[:, :, L:].flatten(1, 2)], dim=1)
            v = self.views_embed(_volume_layout(views))
            v = v + preact_pair(self.pair_conv1, self.pair_conv2, v)

        logits, depths = [], []
        last = len(self.hourglasses) - 1
        for k, (hourglass, head) in enumerate(zip(self.hourglasses, self.heads)):
            v = hourglass(v)
            if k < last and not intermediate:
                continue  # inference reads only the last head: skip the others (a third of the 3D time)
            lg = head(v, (H, W))
            logits.append(lg)
            depths.append(soft_argmax(lg, self.depth_values))

        confidence = sigma = None
        if uncertainty and self.uncertainty is not None:
            confidence = self.uncertainty(v, (H, W))
            sigma = sigma_from_confidence(confidence, self.cfg.sigma_scale, self.cfg.sigma_eps)
        return DepthOutput(depths=depths, logits=logits, confidence=confidence, sigma=sigma,
                           entropy=entropy(logits[-1]) if uncertainty else None, depth_values=self.depth_values)
