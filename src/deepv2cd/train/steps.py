"""One training step of each stage: inputs, forward pass and loss (DESIGN.md section 5.2).

Stage 1 (``motion``): the motion network alone, fed the (filled) ground-truth depth, its initial
poses perturbed by ``exp(delta * N(0, 1))``; loss ``L_flow`` (+ DeepV2D's two small terms).

Stage 2 (``joint``): the motion network gets the ground-truth depth with a probability that decays
over the stage, otherwise the depth predicted for that clip in the previous epoch (the prediction
cache); the depth network gets the ground-truth poses for the first ``gt_pose_fraction`` of the
stage, then the poses the motion network just predicted; loss ``L_spvd`` (or ``L_semi``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .. import losses as L
from ..data.clip import Clip
from ..models.outputs import scale_translation
from .cache import PredictionCache, clip_key
from .config import StageConfig, TrainConfig


@dataclass
class StepResult:
    """The loss of a step, its parts for logging, and what the trainer needs afterwards."""

    loss: torch.Tensor
    parts: dict[str, float]
    depth: torch.Tensor | None = None  # [B, H, W] metres, final prediction (joint stages)
    sigma: torch.Tensor | None = None  # [B, H, W] metres


def supervision_depth(batch: Clip) -> torch.Tensor:
    """The keyframe depth the losses compare against (metres, 0 = none)."""
    return batch.depth


def motion_input_depth(batch: Clip) -> torch.Tensor:
    """Ground-truth keyframe depth for the motion network, holes filled (metres)."""
    return L.fill_depth(batch.depth)


def motion_step(model, batch: Clip, stage: StageConfig, config: TrainConfig, gen: torch.Generator) -> StepResult:
    """Stage 1: motion network alone on ground-truth depth with perturbed initial poses."""
    cfg = model.config
    s = cfg.depth_scale
    B, N = batch.images.shape[:2]
    noise = torch.randn(B, N, 6, generator=gen) * torch.tensor(stage.pose_noise)
    depth_in = motion_input_depth(batch)
    out = model.motion_only(batch.images, depth_in, None, batch.intrinsics,
                            pose_perturbation=noise.to(batch.images.device)).motion[0]
    poses_gt = scale_translation(batch.poses, s)
    loss, parts = L.motion_supervised_loss([out], poses_gt, _downsample(depth_in * s), config.loss)
    return StepResult(loss=loss, parts=parts)


def joint_step(
    model,
    batch: Clip,
    stage: StageConfig,
    config: TrainConfig,
    gen: torch.Generator,
    progress: float,
    cache: PredictionCache | None,
) -> StepResult:
    """Stage 2: both networks on the combined loss.

    Args:
        progress: fraction of the stage done, in [0, 1] (drives the two schedules).
        cache: the prediction cache (None = always ground-truth depth for the motion network).
    """
    cfg = model.config
    s = cfg.depth_scale
    B = batch.images.shape[0]
    device = batch.images.device

    # motion input: ground truth with a decaying probability, else last epoch's prediction
    p_gt = stage.gt_depth_start + (stage.gt_depth_end - stage.gt_depth_start) * progress
    depth_gt_filled = motion_input_depth(batch)
    depth_in = depth_gt_filled.clone()
    used_cache = 0
    if cache is not None:
        for b in range(B):
            if torch.rand((), generator=gen) >= p_gt:
                cached = cache.get(clip_key(_meta(batch, b)))
                if cached is not None and cached.shape == depth_in.shape[1:]:
                    depth_in[b] = cached.to(device)
                    used_cache += 1
    motion = model.motion_only(batch.images, depth_in, None, batch.intrinsics).motion[0]

    poses_gt = scale_translation(batch.poses, s)
    use_gt_poses = progress < stage.gt_pose_fraction
    # depth_only takes metres; motion.final_poses is in the internal unit
    depth_poses_m = batch.poses if use_gt_poses else scale_translation(motion.final_poses.detach(), 1.0 / s)
    depth = model.depth_only(batch.images, depth_poses_m, batch.intrinsics).depth[0]
    depth_poses = scale_translation(depth_poses_m, s)

    gt = supervision_depth(batch) * s
    if stage.mode == "supervised":
        loss_d, parts_d = L.depth_supervised_loss([depth], gt, batch.images[:, 0], config.loss,
                                                  focal=cfg.uncertainty_head)
        loss_m, parts_m = L.motion_supervised_loss([motion], poses_gt, _downsample(depth_gt_filled * s), config.loss)
        loss = loss_d + loss_m
        parts = {**parts_d, **parts_m}
    else:
        loss, parts = L.semi_supervised_loss(batch.images, batch.intrinsics, [depth], depth_poses, [motion],
                                             poses_gt, config.loss)
    parts["cache_used"] = float(used_cache)
    parts["gt_poses"] = float(use_gt_poses)
    sigma = None if depth.sigma is None else depth.sigma.detach() / s
    return StepResult(loss=loss, parts=parts, depth=depth.depth.detach() / s, sigma=sigma)


def _meta(batch: Clip, b: int) -> dict:
    return batch.meta[b] if isinstance(batch.meta, list) else batch.meta


def _downsample(depth: torch.Tensor) -> torch.Tensor:
    """Keyframe depth at the motion network's 1/4 resolution (as the motion network samples it)."""
    from ..models.motion import downsample_depth

    return downsample_depth(depth)
