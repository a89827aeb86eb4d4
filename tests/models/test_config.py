"""ModelConfig: presets, JSON round trip, validation."""

import dataclasses
import json

import pytest

from deepv2cd.models import ModelConfig


@pytest.mark.parametrize("name", ["paper", "cpu"])
def test_json_round_trip(name):
    cfg = ModelConfig.preset(name)
    text = json.dumps(cfg.to_dict())
    back = ModelConfig.from_dict(json.loads(text))
    assert back == cfg
    assert isinstance(back.pose_dims, tuple)


def test_paper_preset_numbers():
    cfg = ModelConfig.preset("paper")
    assert (cfg.height, cfg.width, cfg.frames, cfg.depth_bins, cfg.feature_dim) == (192, 1088, 5, 32, 32)
    assert (cfg.min_depth, cfg.max_depth, cfg.depth_scale) == (1.0, 80.0, 0.1)
    assert (cfg.sigma_scale, cfg.sigma_eps, cfg.iterations) == (2.0, 0.25, 5)
    assert (cfg.hg3d_count, cfg.hg3d_levels, cfg.flow_updates, cfg.gn_steps) == (2, 4, 3, 2)
    assert (cfg.lambda_ep, cfg.lambda_lm) == (100.0, 1e-4)
    assert cfg.uncertainty_head


def test_cpu_preset_is_the_same_structure_one_level_less():
    paper, cpu = ModelConfig.preset("paper"), ModelConfig.preset("cpu")
    assert cpu.hg3d_levels == paper.hg3d_levels - 1 and cpu.hg2d_levels == paper.hg2d_levels - 1
    assert cpu.hg3d_count == paper.hg3d_count and cpu.hg2d_count == paper.hg2d_count
    assert cpu.depth_bins == 32 and cpu.height * cpu.width < paper.height * paper.width


def test_replace_and_frozen():
    cfg = ModelConfig.preset("cpu")
    assert dataclasses.replace(cfg, uncertainty_head=False).uncertainty_head is False
    assert cfg.replace(iterations=3).iterations == 3
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.height = 10


def test_unknown_key_is_named():
    data = ModelConfig.preset("cpu").to_dict()
    data["hourglass_colour"] = 3
    with pytest.raises(ValueError, match="hourglass_colour"):
        ModelConfig.from_dict(data)


@pytest.mark.parametrize(
    "change, word",
    [
        ({"height": 100}, "multiples of 32"),
        ({"min_depth": 90.0}, "min_depth"),
        ({"depth_bins": 20}, "depth_bins"),
        ({"depth_norm": "layer"}, "depth_norm"),
        ({"frames": 1}, "frames"),
        ({"uncertainty_head": 1}, "uncertainty_head"),
        ({"feature_dim": 2.5}, "feature_dim"),
        ({"flow_dims": (16, 32)}, "flow_dims"),
    ],
)
def test_bad_values_raise_one_clear_error(change, word):
    with pytest.raises(ValueError, match=word):
        ModelConfig.preset("cpu").replace(**change)


def test_unknown_preset():
    with pytest.raises(ValueError, match="unknown preset"):
        ModelConfig.preset("huge")
