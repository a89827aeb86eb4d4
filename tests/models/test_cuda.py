"""CUDA: the same outputs as the CPU, bf16 on the tensor cores, a training step (skipped without a GPU).

``python benchmarks/gpu_check.py`` runs these and times both presets on the first CUDA machine at hand.
"""

import pytest
import torch

from deepv2cd.models import DeepV2cD, ModelConfig

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")


def _clip(cfg, batch=1):
    g = torch.Generator().manual_seed(0)
    images = torch.rand(batch, 3, 3, cfg.height, cfg.width, generator=g) * 255
    K = torch.tensor([[0.6 * cfg.width, 0.6 * cfg.width, (cfg.width - 1) / 2, (cfg.height - 1) / 2]]).repeat(batch, 1)
    return images, K


def test_cuda_fp32_matches_cpu():
    torch.manual_seed(0)
    cfg = ModelConfig.preset("cpu").replace(height=64, width=128, frames=3)
    model = DeepV2cD(cfg).eval()
    images, K = _clip(cfg)
    cpu = model.predict(images, K, iterations=2, precision="fp32")
    gpu = model.cuda().predict(images.cuda(), K.cuda(), iterations=2, precision="fp32")
    torch.backends.cuda.matmul.allow_tf32 = False
    assert torch.allclose(cpu.depth, gpu.depth.cpu(), rtol=1e-3, atol=1e-2)
    assert torch.allclose(cpu.poses, gpu.poses.cpu(), atol=1e-3)


def test_cuda_auto_precision_is_bf16_on_ampere_and_newer():
    from deepv2cd.models.precision import resolve_precision

    major = torch.cuda.get_device_capability()[0]
    assert resolve_precision("auto", "cuda") == ("bf16" if major >= 8 else "fp32")


def test_cuda_bf16_training_step_is_finite():
    torch.manual_seed(0)
    cfg = ModelConfig.preset("cpu").replace(frames=3)
    model = DeepV2cD(cfg).cuda().train()
    images, K = _clip(cfg, batch=2)
    images, K = images.cuda(), K.cuda()
    out = model(images, K, precision="bf16", depth_init=torch.full((2, cfg.height, cfg.width), 10.0, device="cuda"))
    loss = sum(d.mean() for d in out.depths) + out.sigmas[-1].mean()
    loss.backward()
    assert torch.isfinite(loss)
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
