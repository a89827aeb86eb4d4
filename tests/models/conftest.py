"""Fixtures for the model tests: tiny configurations and an analytic, ray-cast corridor scene."""

from __future__ import annotations

import pytest
import torch
from corridor_scene import corridor_clip

from deepv2cd.data import Clip
from deepv2cd.models import ModelConfig

# the cpu preset's structure at a tiny size (features at 8 x 16), so every test runs in seconds
TINY = dict(height=32, width=64)


@pytest.fixture
def tiny_config() -> ModelConfig:
    return ModelConfig.preset("cpu").replace(**TINY)


@pytest.fixture
def corridor() -> Clip:
    torch.manual_seed(0)
    return corridor_clip()
