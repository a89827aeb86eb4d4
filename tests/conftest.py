"""Shared test settings: one thread (the suite runs on small CPUs), deterministic seeds."""

import os
from pathlib import Path

import pytest
import torch

torch.set_num_threads(int(os.environ.get("DEEPV2CD_TEST_THREADS", "1")))

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield


@pytest.fixture
def shared_data() -> Path:
    """The shared real demo clips and split files; tests needing them skip when they are absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data folder {SHARED_DATA} is absent")
    return SHARED_DATA
