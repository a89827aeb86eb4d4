"""Motion network: camera poses of every frame from the images and a keyframe depth (Flow-SE3).

    g^0       = pose initialisation (or given poses)
    F_i       = encoder(I_i)                                   [B, N, C, H/4, W/4]
    for each of ``flow_updates`` updates (weights shared):
        x_ij  = Psi(g_j g_i^-1, x, Z)                          reprojection of keyframe pixels
        R, W  = flownet([F_i, Phi(F_j, x_ij)])                 residual flow, confidence
        t_ij  = x_ij + R                                       Gauss-Newton targets
        g     <- GN(g; t, sigmoid(W), Z)  x ``gn_steps``       (J^T W J + lambda_ep I + lambda_lm diag) xi = J^T W r

Keyframe mode uses the edges ``0 -> j`` and keeps the keyframe pose fixed; global mode uses every
pair ``i != j`` with a depth map per frame. Poses and depth are in the internal unit.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from .._checks import check_intrinsics, check_shape
from ..geometry import (
    frame_graph,
    pose_update,
    relative_pose,
    reproject,
    sample,
    scale_intrinsics,
    se3_compose,
    se3_exp,
)
from ..geometry.gradients import clip_dangerous_gradients
from .config import ModelConfig
from .flow_net import ResidualFlowNet
from .layers import Stem
from .outputs import MotionOutput
from .pose_init import PoseRegressor
from .precision import fast_layout_2d

# Depth below this (internal unit) is raised to it before reprojection: holes in a filled ground
# truth or zeros at the border must not put points on the camera plane.
MIN_INPUT_DEPTH = 1e-3

# (update index, coords [B, E, h, w, 2], valid [B, E, h, w]) -> (flow, weight logits), both
# [B, E, h, w, 2]: replaces the residual-flow network (diagnostics, the oracle-flow test).
FlowOverride = Callable[[int, torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


class MotionEncoder(nn.Module):
    """Images ``[B, 3, H, W]`` in [-1, 1] -> features ``[B, C, H/4, W/4]`` (stem, then a 1x1 conv)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.stem = Stem(cfg.motion_stem_dim, cfg.motion_stem_blocks, cfg.motion_feature_dim,
                         cfg.motion_encoder_blocks, cfg.motion_norm, cfg.bn_momentum)
        self.embed = nn.Conv2d(cfg.motion_feature_dim, cfg.motion_feature_dim, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.embed(self.stem(x))


def downsample_depth(depth: torch.Tensor) -> torch.Tensor:
    """Depth ``[B, ..., H, W]`` at 1/4 resolution by 4x4 averaging.

    The mean of a 4x4 block sits at the block's centre, which is exactly the 1/4-resolution pixel
    centre of :func:`deepv2cd.geometry.scale_intrinsics` (``c' = (c + 0.5) / 4 - 0.5``).
    """
    lead, (H, W) = depth.shape[:-2], depth.shape[-2:]
    low = F.avg_pool2d(depth.reshape(-1, 1, H, W), 4)
    return low.view(*lead, *low.shape[-2:])


class MotionNetwork(nn.Module):
    """The motion network of DeepV2D (pose initialisation, features, residual flow, Flow-SE3).

    Args:
        cfg: the model configuration.

    Example:
        >>> cfg = ModelConfig.preset("cpu").replace(height=32, width=64)
        >>> net = MotionNetwork(cfg).eval()
        >>> out = net(torch.rand(1, 3, 3, 32, 64) * 255, torch.ones(1, 32, 64),
        ...           torch.tensor([[40.0, 40.0, 31.5, 15.5]]))
        >>> len(out.poses), out.final_poses.shape
        (4, torch.Size([1, 3, 4, 4]))
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.pose_init = PoseRegressor(cfg)
        self.encoder = MotionEncoder(cfg)
        self.flownet = ResidualFlowNet(cfg, 2 * cfg.motion_feature_dim)

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """Features ``[B, N, C, H/4, W/4]`` of every frame of ``images [B, N, 3, H, W]`` (0-255).

        They do not depend on the depth or the poses: coupled inference computes them once per clip.
        """
        B, N, _, H, W = images.shape
        feats = self.encoder(fast_layout_2d(2.0 * images.reshape(B * N, 3, H, W) / 255.0 - 1.0))
        return feats.contiguous().view(B, N, *feats.shape[1:])

    def forward(
        self,
        images: torch.Tensor,
        depth: torch.Tensor,
        intrinsics: torch.Tensor,
        poses: torch.Tensor | None = None,
        mode: str = "keyframe",
        perturbation: torch.Tensor | None = None,
        flow_override: FlowOverride | None = None,
        features: torch.Tensor | None = None,
        residuals: bool = True,
    ) -> MotionOutput:
        """Estimate the poses.

        Args:
            images: ``[B, N, 3, H, W]`` float in [0, 255], keyframe first.
            depth: ``[B, H, W]`` keyframe depth, or ``[B, N, H, W]`` (one per frame, needed in
                global mode), internal unit.
            intrinsics: ``[B, 4]`` at the images' resolution.
            poses: ``[B, N, 4, 4]`` initial poses (internal unit); None runs the pose
                initialisation network. In keyframe mode ``poses[:, 0]`` should be the identity.
            mode: ``"keyframe"`` or ``"global"``.
            perturbation: ``[B, N, 6]`` tangent noise applied to the initial poses,
                ``g <- exp(delta) g`` (training augmentation; the keyframe entry is ignored).
            flow_override: replaces the residual-flow network (see ``FlowOverride``).
            features: ``[B, N, C, H/4, W/4]`` from :meth:`encode` (computed here when None).
            residuals: reproject by the updated poses for ``MotionOutput.residuals`` (the residual
                loss); False leaves them empty (inference).

        Returns:
            :class:`MotionOutput`.
        """
        check_shape("images", images, ["B", "N", 3, "H", "W"])
        B, N, _, H, W = images.shape
        if N < 2:
            raise ValueError(f"images: the motion network needs at least 2 frames, got {N}")
        check_intrinsics("intrinsics", intrinsics)
        check_shape("intrinsics", intrinsics, [B, 4])
        if mode not in ("keyframe", "global"):
            raise ValueError(f"mode: expected 'keyframe' or 'global', got {mode!r}")
        if depth.dim() == 3:
            check_shape("depth", depth, [B, H, W])
            if mode == "global":
                raise ValueError("depth: global mode needs one depth map per frame, [B, N, H, W]")
        else:
            check_shape("depth", depth, [B, N, H, W])

        x = 2.0 * images / 255.0 - 1.0
        initialised = poses is None
        if poses is None:
            poses = self.pose_init(x)
        else:
            check_shape("poses", poses, [B, N, 4, 4])
            poses = poses.to(x.dtype)
        if perturbation is not None:
            check_shape("perturbation", perturbation, [B, N, 6])
            keep_key = torch.ones(N, 1, dtype=x.dtype, device=x.device)
            keep_key[0] = 0.0  # the keyframe (the gauge of both modes) stays where it is
            poses = se3_compose(se3_exp(perturbation.to(x.dtype) * keep_key), poses)  # fp32, not autocast's bf16

        feats = self.encode(images) if features is None else features
        check_shape("features", feats, [B, N, self.cfg.motion_feature_dim, H // 4, W // 4])
        h, w = feats.shape[-2:]
        K4 = scale_intrinsics(intrinsics.to(x.dtype), 0.25)
        Z = downsample_depth(depth.to(x.dtype)).clamp_min(MIN_INPUT_DEPTH)

        ii, jj = frame_graph(N, mode, device=images.device)
        E = ii.numel()
        Z_edges = Z[:, None].expand(B, E, h, w) if Z.dim() == 3 else Z[:, ii]
        K_edges = K4[:, None].expand(B, E, 4).reshape(B * E, 4)
        feats_i = feats[:, ii].reshape(B * E, -1, h, w)
        feats_j = feats[:, jj].reshape(B * E, -1, h, w)

        out = MotionOutput(poses=[poses], depth=Z, intrinsics=K4, ii=ii, jj=jj, initialised=initialised)
        for update in range(self.cfg.flow_updates):
            g = poses.detach() if self.cfg.detach_updates else poses
            T = relative_pose(g[:, ii], g[:, jj]).reshape(B * E, 4, 4)
            coords, in_front = reproject(Z_edges.reshape(B * E, h, w), T, K_edges, return_valid=True)
            warped, inside = sample(feats_j, coords, return_valid=True)
            valid = in_front & inside
            warped = warped * valid[:, None].to(warped.dtype)

            coords = coords.view(B, E, h, w, 2)
            valid = valid.view(B, E, h, w)
            if flow_override is None:
                flow, logits = self.flownet(fast_layout_2d(torch.cat([feats_i, warped], dim=1)))
                # fp32 from here: the targets are pixel positions (bf16 would round them to 1-2 px)
                flow = flow.to(coords.dtype).permute(0, 2, 3, 1).reshape(B, E, h, w, 2)
                logits = logits.to(coords.dtype).permute(0, 2, 3, 1).reshape(B, E, h, w, 2)
            else:
                flow, logits = flow_override(update, coords, valid)

            target = coords + flow
            weight = torch.sigmoid(logits) * valid[..., None].to(logits.dtype)
            t_gn, w_gn = target, weight
            if self.cfg.clip_gn_gradients:  # DeepV2D's guard on the inputs of the solve
                t_gn, w_gn = clip_dangerous_gradients(target), clip_dangerous_gradients(weight)
            # the solve runs in fp64 outside autocast (geometry.pose_update)
            poses = pose_update(g, Z, t_gn, w_gn, K4, mode=mode, steps=self.cfg.gn_steps,
                                lambda_ep=self.cfg.lambda_ep, lambda_lm=self.cfg.lambda_lm)

            out.poses.append(poses)
            out.flows.append(flow)
            out.weight_logits.append(logits)
            out.weights.append(weight)
            out.coords.append(coords)
            out.targets.append(target)
            out.valid.append(valid)
            if residuals:
                T_new = relative_pose(poses[:, ii], poses[:, jj]).reshape(B * E, 4, 4)
                coords_new, valid_new = reproject(Z_edges.reshape(B * E, h, w), T_new, K_edges, return_valid=True)
                both = (valid & valid_new.view(B, E, h, w))[..., None].to(target.dtype)
                out.residuals.append(both * (coords_new.view(B, E, h, w, 2) - target))
        return out
