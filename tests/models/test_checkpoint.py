"""Checkpoints: exact round trip, and one clear error for every kind of bad file."""

import json

import pytest
import torch
from safetensors.torch import save_file

from deepv2cd.models import DeepV2cD, ModelConfig

K = torch.tensor([[38.4, 38.4, 31.5, 15.5]])


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny model with non-default weights and batch-norm statistics, saved once."""
    torch.manual_seed(0)
    model = DeepV2cD(ModelConfig.preset("cpu").replace(height=32, width=64))
    model.train()
    with torch.no_grad():  # move the running statistics away from their initial values
        model(torch.rand(1, 3, 3, 32, 64) * 255, K)
    path = tmp_path_factory.mktemp("ckpt") / "tiny"
    model.save(path, record={"step": 12, "loss": 0.5, "data": "corridor"})
    return model.eval(), path


def test_save_writes_two_files(trained):
    _, path = trained
    assert path.with_name("tiny.safetensors").is_file() and path.with_name("tiny.json").is_file()
    doc = json.loads(path.with_name("tiny.json").read_text())
    assert doc["format"] == "deepv2cd" and doc["training"]["step"] == 12
    assert ModelConfig.from_dict(doc["config"]) == trained[0].config
    assert not list(path.parent.glob(".*"))  # no temporary files left behind


@pytest.mark.parametrize("suffix", ["", ".safetensors", ".json"])
def test_round_trip_gives_identical_outputs(trained, suffix):
    model, path = trained
    loaded = DeepV2cD.from_pretrained(str(path) + suffix)
    assert loaded.config == model.config and not loaded.training
    assert loaded.training_record == {"step": 12, "loss": 0.5, "data": "corridor"}
    images = torch.rand(1, 3, 3, 32, 64) * 255
    a = model.predict(images, K, iterations=2)
    b = loaded.predict(images, K, iterations=2)
    for x, y in [(a.depth, b.depth), (a.sigma, b.sigma), (a.entropy, b.entropy), (a.poses, b.poses)]:
        assert torch.equal(x, y)


def _copy(path, tmp_path, name="copy"):
    dst = tmp_path / name
    dst.with_name(name + ".safetensors").write_bytes(path.with_name("tiny.safetensors").read_bytes())
    dst.with_name(name + ".json").write_text(path.with_name("tiny.json").read_text())
    return dst


def test_truncated_weights(trained, tmp_path):
    dst = _copy(trained[1], tmp_path)
    w = dst.with_name("copy.safetensors")
    data = w.read_bytes()
    w.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated|corrupt"):
        DeepV2cD.from_pretrained(dst)


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 not weights at all", b"\xff" * 64])
def test_foreign_weights(trained, tmp_path, content):
    dst = _copy(trained[1], tmp_path)
    dst.with_name("copy.safetensors").write_bytes(content)
    with pytest.raises(ValueError, match="safetensors"):
        DeepV2cD.from_pretrained(dst)


def test_safetensors_from_elsewhere(trained, tmp_path):
    dst = _copy(trained[1], tmp_path)
    save_file({"weight": torch.zeros(3)}, str(dst.with_name("copy.safetensors")))
    with pytest.raises(ValueError, match="not deepv2cd weights"):
        DeepV2cD.from_pretrained(dst)


@pytest.mark.parametrize("text", ["{not json", json.dumps({"format": "other", "config": {}}), "[1, 2]"])
def test_foreign_json(trained, tmp_path, text):
    dst = _copy(trained[1], tmp_path)
    dst.with_name("copy.json").write_text(text)
    with pytest.raises(ValueError, match="not a deepv2cd checkpoint"):
        DeepV2cD.from_pretrained(dst)


def test_config_that_does_not_match_the_weights(trained, tmp_path):
    dst = _copy(trained[1], tmp_path)
    doc = json.loads(dst.with_name("copy.json").read_text())
    doc["config"]["feature_dim"] = 24
    dst.with_name("copy.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="does not match the weights.*feature_dim"):
        DeepV2cD.from_pretrained(dst)


def test_weights_of_another_model(trained, tmp_path):
    # consistent files of a different architecture under this checkpoint's JSON
    other = DeepV2cD(ModelConfig.preset("cpu").replace(height=32, width=64, uncertainty_head=False))
    other.save(tmp_path / "other")
    dst = _copy(trained[1], tmp_path)
    dst.with_name("copy.safetensors").write_bytes((tmp_path / "other.safetensors").read_bytes())
    with pytest.raises(ValueError, match="does not match the weights.*uncertainty_head"):
        DeepV2cD.from_pretrained(dst)


def test_tensors_that_do_not_match_the_config(trained, tmp_path):
    # metadata and JSON agree, but a tensor has the wrong shape
    from deepv2cd.models.checkpoint import save_checkpoint

    model = trained[0]
    state = dict(model.state_dict())
    key = next(k for k in state if k.endswith("weight"))
    state[key] = torch.zeros(1)
    save_checkpoint(tmp_path / "bad", model.config, state)
    with pytest.raises(ValueError, match="wrong shape"):
        DeepV2cD.from_pretrained(tmp_path / "bad")


def test_missing_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing.json"):
        DeepV2cD.from_pretrained(tmp_path / "nothing")


def test_record_must_be_json(tmp_path):
    model = DeepV2cD(ModelConfig.preset("cpu").replace(height=32, width=64))
    with pytest.raises(ValueError, match="record"):
        model.save(tmp_path / "m", record={"when": object()})
    assert not list(tmp_path.iterdir())
