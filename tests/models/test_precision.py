"""bf16 against fp32, the exact rewrites of the fast path, and the precision switch."""

import warnings

import pytest
import torch

from deepv2cd.data import collate
from deepv2cd.data.synthdrive import SynthDrive
from deepv2cd.models import DeepV2cD, ModelConfig, scale_translation
from deepv2cd.models.cost_volume import pairwise_cost_volume
from deepv2cd.models.precision import has_fast_bf16, resolve_precision

SIZE = (64, 128)


@pytest.fixture(scope="module")
def clip():
    return collate([SynthDrive.split("val", frames=3, size=SIZE, gt="dense")[0]])


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    m = DeepV2cD(ModelConfig.preset("cpu").replace(height=SIZE[0], width=SIZE[1], frames=3)).eval()
    # non-trivial batch-norm statistics, as a trained model has
    with torch.no_grad():
        for mod in m.modules():
            if isinstance(mod, torch.nn.modules.batchnorm._BatchNorm) and mod.affine:
                mod.running_mean.uniform_(-0.2, 0.2)
                mod.running_var.uniform_(0.5, 2.0)
                mod.weight.uniform_(0.5, 1.5)
    return m


def test_resolve_precision():
    assert resolve_precision("fp32") == "fp32" and resolve_precision("bf16") == "bf16"
    assert resolve_precision("auto", "cpu") == ("bf16" if has_fast_bf16("cpu") else "fp32")
    with pytest.raises(ValueError, match="precision: expected one of auto, fp32, bf16, got 'fp16'"):
        resolve_precision("fp16")


def test_bf16_without_the_matrix_units_warns_once(monkeypatch):
    from deepv2cd.models import precision

    monkeypatch.setattr(precision, "_cpu_flags", lambda: frozenset({"avx2", "fma"}))
    precision._warn_slow_bf16.cache_clear()
    with pytest.warns(RuntimeWarning, match="precision bf16: cpu has no fast bf16 .* use precision auto or fp32"):
        assert resolve_precision("bf16") == "bf16"  # allowed: the same results, only slower
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        resolve_precision("bf16")  # once per process
        assert resolve_precision("auto") == "fp32"
        monkeypatch.setattr(precision, "_cpu_flags", lambda: frozenset({"avx512_bf16", "amx_bf16"}))
        precision._warn_slow_bf16.cache_clear()
        if torch.backends.mkldnn.is_available():
            assert resolve_precision("bf16") == "bf16" and resolve_precision("auto") == "bf16"
    precision._warn_slow_bf16.cache_clear()


def test_bf16_predictions_match_fp32():
    """The shipped model on SynthDrive validation clips: bf16 and fp32 agree far inside its error."""
    from pathlib import Path

    weights = Path(__file__).resolve().parents[2] / "weights" / "deepv2cd-driving"
    model = DeepV2cD.from_pretrained(weights)
    cfg = model.config
    # Where the CPU emulates bf16 (about 30x slower than fp32), one clip and two iterations keep
    # this quick; with the matrix units, six clips and predict's five iterations.
    clips, iterations = (6, 5) if has_fast_bf16("cpu") else (1, 2)
    data = SynthDrive.split("val", frames=5, size=(cfg.height, cfg.width))
    clip = collate([data[i] for i in range(clips)])
    a = model.predict(clip.images, clip.intrinsics, precision="fp32", iterations=iterations)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the slow-bf16 warning, tested above
        b = model.predict(clip.images, clip.intrinsics, precision="bf16", iterations=iterations)
    assert a.precision == "fp32" and b.precision == "bf16"
    for name in ("depth", "sigma", "entropy", "poses", "confidence"):
        y = getattr(b, name)
        assert y.dtype == torch.float32 and torch.isfinite(y).all(), name  # public outputs stay fp32
    assert ((a.depth - b.depth).abs() / a.depth).mean() < 0.01  # the model's own abs rel is ~0.10
    assert (a.entropy - b.entropy).abs().mean() < 0.02
    assert (a.sigma - b.sigma).abs().mean() < 0.01 * a.sigma.mean()
    travel = a.poses[:, 1:, :3, 3].norm(dim=-1)
    moved = (a.poses - b.poses)[:, 1:, :3, 3].norm(dim=-1)
    assert (moved < 0.05 * travel + 0.03).all() and moved.mean() < 0.02, moved
    # and the error against the true poses is the same
    from deepv2cd.eval.poses import pose_errors

    def mean_errors(pred):
        errs = [pose_errors(pred.poses[i], clip.poses[i]) for i in range(len(clip.images))]
        return {k: float(torch.stack([e[k].mean() for e in errs]).mean()) for k in ("trans_m", "rot_deg")}

    ea, eb = mean_errors(a), mean_errors(b)
    assert abs(ea["trans_m"] - eb["trans_m"]) < 0.15 * ea["trans_m"] + 0.02, (ea, eb)
    assert abs(ea["rot_deg"] - eb["rot_deg"]) < 0.15 * ea["rot_deg"] + 0.05, (ea, eb)


def test_bf16_training_step_gives_fp32_losses_and_gradients(model, clip):
    m = DeepV2cD(model.config).train()
    m.load_state_dict(model.state_dict())
    out = m(clip.images, clip.intrinsics, precision="bf16", depth_init=torch.full(clip.depth.shape, 10.0))
    assert all(d.dtype == torch.float32 for d in out.depths)
    assert all(p.dtype == torch.float32 for p in out.pose_sets)
    loss = sum(d.mean() for d in out.depths) + out.sigmas[-1].mean()
    loss.backward()
    grads = [p.grad for p in m.parameters() if p.grad is not None]
    assert grads and all(g.dtype == torch.float32 and torch.isfinite(g).all() for g in grads)


def test_embedded_pairs_equal_the_embedded_pairwise_volume(model, clip):
    """The 1x1x1 embedding before the plane sweep equals embedding the 2L-channel volume."""
    net = model.depth
    poses = scale_translation(clip.poses, model.config.depth_scale)
    from deepv2cd.geometry import scale_intrinsics

    K4 = scale_intrinsics(clip.intrinsics, 0.25)
    with torch.no_grad():
        feats = net.encode(clip.images).double()
        net64 = net.double()
        fast = net64._embedded_pairs(feats, poses.double(), K4.double())
        volume = pairwise_cost_volume(feats, poses.double(), K4.double(), net64.depth_values.double())
        slow = torch.nn.functional.conv3d(volume.flatten(0, 1), net64.pair_embed.weight, net64.pair_embed.bias)
        net.float()
    assert torch.allclose(fast, slow, atol=1e-10)


def test_encoders_run_once_per_clip_and_give_the_same_outputs(model, clip):
    calls = {"motion": 0, "depth": 0}
    hooks = [model.motion.encoder.register_forward_hook(lambda *a: calls.__setitem__("motion", calls["motion"] + 1)),
             model.depth.encoder.register_forward_hook(lambda *a: calls.__setitem__("depth", calls["depth"] + 1))]
    try:
        with torch.no_grad():
            out = model(clip.images, clip.intrinsics, iterations=3)
    finally:
        for h in hooks:
            h.remove()
    assert calls == {"motion": 1, "depth": 1}
    # the same as recomputing the features in every call
    with torch.no_grad():
        depth = torch.full(clip.depth.shape, model.config.init_depth * model.config.depth_scale)
        poses = None
        for it in range(3):
            m = model.motion(clip.images, depth, clip.intrinsics, poses)
            poses = m.final_poses
            d = model.depth(clip.images, poses, clip.intrinsics)
            depth = d.depth
            assert torch.equal(m.final_poses, out.motion[it].final_poses)
            assert torch.equal(d.depth, out.depth[it].depth)


def test_inference_runs_only_the_last_head_with_the_same_result(model, clip):
    with torch.no_grad():
        full = model(clip.images, clip.intrinsics, iterations=2)
        last = model(clip.images, clip.intrinsics, iterations=2, intermediate=False)
    assert len(last.depth[-1].depths) == 1 and len(full.depth[-1].depths) == model.config.hg3d_count
    assert torch.equal(full.final_depth, last.final_depth)
    assert torch.equal(full.depth[-1].sigma, last.depth[-1].sigma)


def test_geometry_ignores_autocast():
    """Poses, reprojection and the plane sweep stay fp32 inside a bf16 region (matmuls included)."""
    from deepv2cd.geometry import reproject, se3_exp

    g = torch.Generator().manual_seed(0)
    xi = torch.randn(2, 6, generator=g) * torch.tensor([0.3, 0.1, 1.0, 0.02, 0.05, 0.01])
    depth = torch.rand(2, 48, 272, generator=g) * 10 + 2
    K = torch.tensor([[181.0, 184.0, 135.5, 23.5]]).repeat(2, 1)
    ref = reproject(depth, se3_exp(xi), K)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        T = se3_exp(xi)
        got = reproject(depth, T, K)
    assert T.dtype == torch.float32 and got.dtype == torch.float32
    assert (got - ref).abs().max() < 1e-3  # bf16 matmuls would be off by up to a pixel
