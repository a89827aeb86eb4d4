"""Every configuration file the project ships loads, validates and builds its model configuration."""

from pathlib import Path

import pytest

from deepv2cd.train import load_config

CONFIGS = sorted((Path(__file__).resolve().parents[2] / "configs").glob("*.yaml"))


def test_configs_are_there():
    names = {p.name for p in CONFIGS}
    assert {"cpu-synthdrive.yaml", "cpu-synthdrive-lidar.yaml", "paper-vkitti2-kitti.yaml"} <= names


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_shipped_config_loads(path):
    config = load_config(path)
    assert config.stages and all(stage.steps > 0 for stage in config.stages)
    config.model_config()  # raises on an unknown model field
    # the CLI's override path reaches a nested setting of each file
    changed = load_config(path, ["stages.0.steps=7"])
    assert changed.stages[0].steps == 7
