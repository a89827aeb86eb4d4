"""One training step of each stage: inputs, forward pass and loss (DESIGN.md section 5.2).

Both stages perturb the motion network's initial poses by ``exp(delta * N(0, 1))`` (DeepV2D's
``DELTA``).

Stage 1 (``motion``): the motion network alone, fed the (filled) ground-truth depth; loss
``L_flow`` (+ DeepV2D's two small terms).

Stage 2 (``joint``), as DeepV2D's ``trainer.py``:

- the motion network's input depth: in a supervised stage the filled ground truth with probability
  ``min(1, 2 * 0.02^(t / T))`` (one draw per step), otherwise the depth predicted for the clip the
  last time it was seen (the prediction cache, ground truth where it holds none); in a
  semi-supervised stage never the ground truth: the cached prediction, else the depth network's
  current prediction from the known poses;
- the depth network gets the poses the motion network just predicted; for the first
  ``pose_grad_after`` steps the depth loss's gradient is stopped at them, then it reaches the
  motion network (``depth_gt_poses`` feeds ground-truth poses instead, an explicit option);
- loss ``L_spvd`` (or ``L_semi``, which reads no depth ground truth).

An ``uncertainty`` stage: the model's coupled inference exactly as ``predict`` runs it (both
networks frozen, the configured number of iterations), then the focal loss of its last depth head,
in which only sigma, the uncertainty head's output, can change.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .. import losses as L
from ..data.clip import Clip
from ..models.outputs import scale_translation
from .cache import PredictionCache, clip_key, to_clip_geometry
from .config import StageConfig, TrainConfig
from .optim import l2_weight_terms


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


def gt_depth_probability(step: int, decay_steps: int) -> float:
    """DeepV2D's ``min(1, 2 * 0.02^(t / T))``: 1 until ``t = 0.177 T``, 0.04 at ``t = T``.

    Example:
        >>> gt_depth_probability(0, 100), round(gt_depth_probability(100, 100), 4)
        (1.0, 0.04)
    """
    return min(1.0, 2.0 * 0.02 ** (step / decay_steps))


def pose_perturbation(batch: Clip, stage: StageConfig, gen: torch.Generator) -> torch.Tensor:
    """``[B, N, 6]`` tangent noise ``delta * N(0, 1)`` for the motion network's initial poses."""
    B, N = batch.images.shape[:2]
    noise = torch.randn(B, N, 6, generator=gen) * torch.tensor(stage.pose_noise)
    return noise.to(batch.images.device)


def _with_regularization(loss: torch.Tensor, model, config: TrainConfig, parts: dict, modules=None) -> torch.Tensor:
    """``loss`` plus DeepV2D's L2 terms when ``config.weight_regularization`` asks for them."""
    if not config.weight_regularization:
        return loss
    reg = l2_weight_terms(model, modules=modules)
    parts["l2"] = float(reg.detach())
    return loss + reg


def motion_step(model, batch: Clip, stage: StageConfig, config: TrainConfig, gen: torch.Generator,
                precision: str = "fp32") -> StepResult:
    """Stage 1: motion network alone on ground-truth depth with perturbed initial poses.

    ``precision`` (resolved: "fp32" or "bf16") is the networks'; the losses are always fp32.
    """
    s = model.config.depth_scale
    depth_in = motion_input_depth(batch)
    out = model.motion_only(batch.images, depth_in, None, batch.intrinsics,
                            pose_perturbation=pose_perturbation(batch, stage, gen), precision=precision).motion[0]
    poses_gt = scale_translation(batch.poses, s)
    loss, parts = L.motion_supervised_loss([out], poses_gt, _downsample(depth_in * s), config.loss)
    loss = _with_regularization(loss, model, config, parts, [model.motion])
    return StepResult(loss=loss, parts=parts)


def motion_network_depth(
    model, batch: Clip, stage: StageConfig, step: int, gen: torch.Generator, cache: PredictionCache | None,
    precision: str = "fp32",
) -> tuple[torch.Tensor, dict[str, float]]:
    """The keyframe depth (metres, ``[B, H, W]``) the motion network gets in a joint stage.

    Cached depths are stored in the clip's original geometry and brought into the augmented
    clip's (a mirrored clip gets its mirrored prediction).
    """
    B = batch.images.shape[0]
    device = batch.images.device
    cached: list[torch.Tensor | None] = [None] * B
    if cache is not None:
        for b in range(B):
            meta = _meta(batch, b)
            entry = cache.get(clip_key(meta))
            if entry is not None and entry.shape == batch.images.shape[-2:]:
                cached[b] = to_clip_geometry(entry, meta).to(device)
    n_cached = sum(c is not None for c in cached)

    if stage.mode == "semi":
        # no depth ground truth: the model's own depth, cached or predicted now from the known poses
        missing = [b for b in range(B) if cached[b] is None]
        if missing:
            # eval mode: this extra pass must not move the batch-norm statistics (no_grad does not
            # stop them) nor be normalised by the statistics of a sub-batch
            was_training = model.depth.training
            model.depth.eval()
            try:
                with torch.no_grad():
                    idx = torch.tensor(missing, device=device)
                    now = model.depth_only(batch.images[idx], batch.poses[idx], batch.intrinsics[idx],
                                           precision=precision).depth[0]
                    now = now.depth / model.config.depth_scale
            finally:
                model.depth.train(was_training)
            for k, b in enumerate(missing):
                cached[b] = now[k]
        return torch.stack(cached), {"cache_used": float(n_cached), "gt_depth_input": 0.0}

    # supervised: one draw per step (DeepV2D), ground truth where the cache holds nothing
    use_gt = bool(torch.rand((), generator=gen) < gt_depth_probability(step, stage.gt_depth_decay))
    filled = motion_input_depth(batch)
    if use_gt or n_cached == 0:
        return filled, {"cache_used": 0.0, "gt_depth_input": 1.0}
    depth = torch.stack([cached[b] if cached[b] is not None else filled[b] for b in range(B)])
    return depth, {"cache_used": float(n_cached), "gt_depth_input": 0.0}


def joint_step(
    model,
    batch: Clip,
    stage: StageConfig,
    config: TrainConfig,
    gen: torch.Generator,
    step: int,
    cache: PredictionCache | None,
    precision: str = "fp32",
) -> StepResult:
    """Stage 2: both networks on the combined loss.

    Args:
        step: the step within the stage (drives the two schedules).
        cache: the prediction cache (None = no cached depth).
        precision: the networks' precision ("fp32" or "bf16"); the losses are always fp32.
    """
    s = model.config.depth_scale
    depth_in, parts_in = motion_network_depth(model, batch, stage, step, gen, cache, precision)
    motion = model.motion_only(batch.images, depth_in, None, batch.intrinsics,
                               pose_perturbation=pose_perturbation(batch, stage, gen), precision=precision).motion[0]

    poses_gt = scale_translation(batch.poses, s)
    pose_grad = step >= stage.pose_grad_after and not stage.depth_gt_poses
    if stage.depth_gt_poses:
        depth_poses = poses_gt
    elif pose_grad:
        depth_poses = motion.final_poses  # end to end: the depth loss trains the motion network too
    else:
        depth_poses = motion.final_poses.detach()  # DeepV2D's stop_gradient before GT_POSE_ITERS
    # depth_only takes metres; motion.final_poses is in the internal unit
    depth = model.depth_only(batch.images, scale_translation(depth_poses, 1.0 / s), batch.intrinsics,
                             precision=precision).depth[0]

    if stage.mode == "supervised":
        gt = supervision_depth(batch) * s
        loss_d, parts_d = L.depth_supervised_loss([depth], gt, batch.images[:, 0], config.loss,
                                                  focal=model.config.uncertainty_head)
        filled = motion_input_depth(batch) * s
        loss_m, parts_m = L.motion_supervised_loss([motion], poses_gt, _downsample(filled), config.loss)
        loss = loss_d + loss_m
        parts = {**parts_d, **parts_m}
    else:
        loss, parts = L.semi_supervised_loss(batch.images, batch.intrinsics, [depth], depth_poses, [motion],
                                             poses_gt, config.loss)
    loss = _with_regularization(loss, model, config, parts)
    parts.update(parts_in)
    parts["pose_grad"] = float(pose_grad)
    sigma = None if depth.sigma is None else depth.sigma.detach() / s
    return StepResult(loss=loss, parts=parts, depth=depth.depth.detach() / s, sigma=sigma)


def uncertainty_step(model, batch: Clip, config: TrainConfig, precision: str = "fp32") -> StepResult:
    """The uncertainty head alone, on the errors the model makes at inference.

    sigma is the scale of the focal loss's Laplace target ``P*`` (the paper's
    ``softmax_d(-|z_d - Z*| / sigma)``): with the probability volume ``P`` fixed, the loss is
    smallest for a sigma that spreads ``P*`` as far as ``P``'s mass lies from the ground truth, so
    it learns where the frozen network is wrong. The volume comes from the model's own coupled
    inference (``config.iterations`` motion/depth alternations, eval-mode networks, the poses it
    predicts), not from the one-iteration training pass, because inference-time errors, those of
    the predicted poses included, are the ones sigma is asked to rank.

    Only the uncertainty head may hold trainable parameters (:func:`~deepv2cd.train.schedule.set_stage_mode`):
    autograd then records nothing before it, and the step costs an inference plus the head's
    backward pass.
    """
    s = model.config.depth_scale
    out = model(batch.images, batch.intrinsics, iterations=model.config.iterations, precision=precision,
                intermediate=False)
    d = out.depth[-1]
    gt = supervision_depth(batch) * s
    valid = gt > 0
    focal = L.depth_focal_loss(d.logits[-1].detach(), d.depth_values, gt, d.sigma, valid,
                               delta=config.loss.focal_delta, form=config.loss.focal_form)
    loss = config.loss.focal * focal  # the weight of the joint stages: the head gets the same gradient
    parts = {"focal": float(focal.detach()), "sigma_mean": float(L.masked_mean(d.sigma.detach(), valid) / s)}
    return StepResult(loss=loss, parts=parts, depth=d.depth.detach() / s, sigma=d.sigma.detach() / s)


def _meta(batch: Clip, b: int) -> dict:
    return batch.meta[b] if isinstance(batch.meta, list) else batch.meta


def _downsample(depth: torch.Tensor) -> torch.Tensor:
    """Keyframe depth at the motion network's 1/4 resolution (as the motion network samples it)."""
    from ..models.motion import downsample_depth

    return downsample_depth(depth)
