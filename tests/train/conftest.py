"""A tiny run configuration shared by the training tests (32 x 64 images, 3 frames, few steps)."""

import pytest
import yaml

TINY_MODEL = {"preset": "cpu", "height": 32, "width": 64, "frames": 3}


def tiny_config(tmp_path, stages, **extra) -> str:
    data = {
        "model": {**TINY_MODEL, **extra.pop("model", {})},
        "seed": 3,
        "checkpoint_every": 2,
        "val_every": 0,
        "val_clips": 0,
        "log_every": 1,
        "threads": 1,
        "deterministic": True,
        "augment": {"color": True, "flip": True},
        "stages": stages,
        **extra,
    }
    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


@pytest.fixture
def make_config(tmp_path):
    return lambda stages, **extra: tiny_config(tmp_path, stages, **extra)
