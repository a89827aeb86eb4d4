"""The model can learn: gradients reach every parameter, and a few steps fit one SynthDrive clip."""

import torch
import torch.nn.functional as F

from deepv2cd.data import collate
from deepv2cd.data.synthdrive import SynthDrive
from deepv2cd.geometry import induced_flow, relative_pose
from deepv2cd.models import DeepV2cD, ModelConfig, scale_translation


def _flow(poses, Z, m):
    """Flow induced at 1/4 resolution along the motion output's edges."""
    E = m.ii.numel()
    T = relative_pose(poses[:, m.ii], poses[:, m.jj]).flatten(0, 1)
    return induced_flow(Z.repeat_interleave(E, 0), T, m.intrinsics.repeat_interleave(E, 0))


def supervised_loss(out, batch, scale):
    """A small supervised loss in the internal unit: L1 on every depth, a flow loss on every pose
    set, a focal-style term that trains sigma, DeepV2D's residual and confidence terms."""
    gt = batch.depth * scale
    valid = gt > 0
    loss = sum((d - gt).abs()[valid].mean() for d in out.depths)

    g_true = scale_translation(batch.poses, scale)
    Z = F.avg_pool2d(gt[:, None], 4)[:, 0].clamp_min(1e-3)
    for m in out.motion:
        target = _flow(g_true, Z, m)
        loss = loss + sum((_flow(p, Z, m) - target).abs().clamp(max=100).mean() for p in m.poses)
        loss = loss + 0.01 * sum((w * r**2).mean() for w, r in zip(m.weights, m.residuals))
        loss = loss + 0.01 * sum(F.softplus(-lg).mean() for lg in m.weight_logits)

    for d in out.depth:
        if d.sigma is None:
            continue
        z = d.depth_values.view(1, -1, 1, 1)
        target = F.softmax(-(z - gt[:, None]).abs() / d.sigma[:, None], dim=1)
        logp = F.log_softmax(d.logits[-1], dim=1)
        loss = loss + 0.1 * (-(target * logp).sum(1))[valid].mean()
    return loss


def _batch(cfg):
    """One training clip of SynthDrive (dense ground truth, 0 = sky) and its filled depth."""
    batch = collate([SynthDrive.split("train", frames=3, size=(cfg.height, cfg.width), gt="dense")[0]])
    assert (batch.depth > 0).float().mean() > 0.5
    return batch, torch.where(batch.depth > 0, batch.depth, torch.full_like(batch.depth, cfg.max_depth))


def test_every_parameter_gets_a_finite_nonzero_gradient():
    torch.manual_seed(0)
    cfg = ModelConfig.preset("cpu").replace(height=32, width=64)
    model = DeepV2cD(cfg).train()
    batch, filled = _batch(cfg)
    out = model(batch.images, batch.intrinsics, depth_init=filled)
    supervised_loss(out, batch, cfg.depth_scale).backward()
    bad = [name for name, p in model.named_parameters()
           if p.grad is None or not torch.isfinite(p.grad).all() or p.grad.abs().max() == 0]
    assert not bad, f"{len(bad)} parameters without a useful gradient, e.g. {bad[:5]}"


def test_thirty_steps_on_one_clip_halve_the_depth_error():
    torch.manual_seed(0)
    cfg = ModelConfig.preset("cpu").replace(height=32, width=64)
    model = DeepV2cD(cfg).train()
    batch, filled = _batch(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    valid = batch.depth > 0

    def depth_error(out):
        return (out.final_depth / cfg.depth_scale - batch.depth).abs()[valid].mean().item()

    errors = []
    for _ in range(30):
        out = model(batch.images, batch.intrinsics, depth_init=filled)
        errors.append(depth_error(out))
        loss = supervised_loss(out, batch, cfg.depth_scale)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        final = depth_error(model(batch.images, batch.intrinsics, depth_init=filled))
    print(f"\ndepth L1 (m): start {errors[0]:.2f}, after 30 steps {final:.2f}")
    assert final <= 0.5 * errors[0], errors + [final]
