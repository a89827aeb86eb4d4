"""``compile_networks``: torch.compile of the convolutional layers gives eager's outputs (bf16 tolerance)."""

import shutil

import pytest
import torch

from deepv2cd.models import DeepV2cD, ModelConfig


def test_compiled_model_matches_eager():
    if shutil.which("g++") is None and shutil.which("c++") is None and shutil.which("clang++") is None:
        pytest.skip("torch.compile's CPU backend needs a C++ compiler, none found")
    torch.manual_seed(0)
    cfg = ModelConfig.preset("cpu").replace(height=32, width=64, frames=3)
    eager = DeepV2cD(cfg).eval()
    compiled = DeepV2cD(cfg).eval()
    compiled.load_state_dict(eager.state_dict())
    compiled.compile_networks()
    g = torch.Generator().manual_seed(0)
    images = torch.rand(1, 3, 3, 32, 64, generator=g) * 255
    K = torch.tensor([[40.0, 40.0, 31.5, 15.5]])
    a = eager.predict(images, K, iterations=2, precision="bf16")
    try:
        b = compiled.predict(images, K, iterations=2, precision="bf16")
    except Exception as exc:  # a torch build or machine that cannot compile
        if "compil" in str(exc).lower() or "inductor" in type(exc).__module__:
            pytest.skip(f"torch.compile unavailable here: {str(exc).splitlines()[0][:200]}")
        raise
    assert ((a.depth - b.depth).abs() / a.depth).mean() < 0.01
    assert (a.entropy - b.entropy).abs().mean() < 0.05
    assert (a.sigma - b.sigma).abs().mean() < 0.02 * a.sigma.mean()
    # the parameters and the checkpoint are the eager model's
    assert compiled.state_dict().keys() == eager.state_dict().keys()
