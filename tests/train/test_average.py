"""The weight average: the closed-form EMA of weights and batch-norm statistics, in a stage and on resume."""

import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from deepv2cd.train import Trainer, load_config
from deepv2cd.train import trainer as trainer_module
from deepv2cd.train.average import WeightAverage

STAGE = {"name": "joint", "kind": "joint", "data": "synthdrive", "train_clips": 2, "steps": 3, "batch_size": 1,
         "lr_depth": 1e-3, "lr_motion": 1e-4}


def _net():
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Conv2d(2, 3, 3), torch.nn.BatchNorm2d(3))


def _floats(state):
    return {k: v for k, v in state.items() if v.is_floating_point()}


def test_average_is_the_closed_form_ema_of_weights_and_running_statistics():
    net, d = _net(), 0.3
    avg = WeightAverage(net, d)
    snapshots = []
    for _ in range(3):
        with torch.no_grad():
            for p in net.parameters():
                p.add_(torch.randn_like(p))
        net(torch.randn(4, 2, 6, 6))  # train mode: moves the running statistics
        snapshots.append({k: v.clone() for k, v in _floats(net.state_dict()).items()})
        avg.update(net)
    assert avg.updates == 3
    w1, w2, w3 = snapshots
    for k in w1:  # A3 = d (d W1 + (1 - d) W2) + (1 - d) W3
        expected = d * (d * w1[k] + (1 - d) * w2[k]) + (1 - d) * w3[k]
        torch.testing.assert_close(avg.module.state_dict()[k], expected, rtol=1e-6, atol=1e-6)
    assert "1.running_mean" in w1 and not torch.allclose(w1["1.running_mean"], w3["1.running_mean"])

    # into a checkpoint's tensors and back, then into the trained model
    other = WeightAverage(_net(), d)
    assert other.load_state_tensors({"rng.torch": torch.zeros(1)}) is False and other.updates == 0
    assert other.load_state_tensors(avg.state_tensors()) is True and other.updates == 3
    target = _net()
    other.copy_to(target)
    for k, v in _floats(avg.module.state_dict()).items():
        assert torch.equal(target.state_dict()[k], v), k


@pytest.mark.parametrize("decay", [0.0, 1.0, -0.5])
def test_average_refuses_a_decay_outside_the_open_interval(decay):
    with pytest.raises(ValueError, match="ema_decay: expected a value in \\(0, 1\\)"):
        WeightAverage(_net(), decay)


def test_ema_decay_config_is_checked(make_config):
    with pytest.raises(ValueError, match="stages.0.ema_decay: expected 0 \\(off\\) or a decay in \\(0, 1\\)"):
        load_config(make_config([{**STAGE, "ema_decay": 1.0}]))


def _checkpoint_weights(run):
    latest = (run / "checkpoints" / "latest").read_text().strip()
    tensors = load_file(f"{run / 'checkpoints' / latest}.safetensors")
    return {k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}


def test_a_stage_validates_and_ends_with_the_average_of_its_steps(tmp_path, make_config, monkeypatch):
    d = 0.25
    common = {"augment": {"color": False, "flip": False}, "optimizer": "adam", "checkpoint_every": 1}
    # the raw weights after each step, from a run without the average stopped after steps 1 and 2
    plain = load_config(make_config([STAGE], **common))
    run = tmp_path / "plain"
    raw = []
    for stop in (1, 2):
        assert Trainer(plain, run, resume=stop > 1, show_progress=False, stop_after=stop).run() is None
        raw.append(_floats(_checkpoint_weights(run)))
    final = Trainer(plain, run, resume=True, show_progress=False).run()
    raw.append(_floats(load_file(f"{final}.safetensors")))

    # the same run keeping the average: it does not change the training, validation at step 2 sees
    # the average of steps 1-2 and the stage ends with the average of steps 1-3
    seen = {}

    def spy(model, dataset, **kwargs):
        seen[len(seen) + 1] = {k: v.clone() for k, v in _floats(model.state_dict()).items()}
        return {"abs_rel": 0.5}

    monkeypatch.setattr(trainer_module, "validate", spy)
    averaged_cfg = load_config(make_config([{**STAGE, "ema_decay": d}], val_every=2, val_clips=1, **common))
    out = Trainer(averaged_cfg, tmp_path / "avg", show_progress=False).run()
    w1, w2, w3 = raw
    assert any(not torch.allclose(w1[k], w3[k]) for k in w1)
    a2 = {k: d * w1[k] + (1 - d) * w2[k] for k in w1}
    a3 = {k: d * a2[k] + (1 - d) * w3[k] for k in w1}
    for k in w1:
        torch.testing.assert_close(seen[1][k], a2[k], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(seen[2][k], a3[k], rtol=1e-5, atol=1e-6)
    ended = load_file(f"{out}.safetensors")
    history = json.loads(Path(f"{out}.json").read_text())["training"]["validation"]
    assert [(h["global_step"], h.get("weights")) for h in history] == [(2, "average"), (3, None)]
    for k in w1:
        torch.testing.assert_close(ended[k], a3[k], rtol=1e-5, atol=1e-6)

    # stopped after step 2 and resumed, the average comes back from the checkpoint: same weights
    stopped = tmp_path / "stopped"
    assert Trainer(averaged_cfg, stopped, show_progress=False, stop_after=2).run() is None
    resumed = Trainer(averaged_cfg, stopped, resume=True, show_progress=False).run()
    again = load_file(f"{resumed}.safetensors")
    for k in ended:
        assert torch.equal(again[k], ended[k]), k

    # a stopped run exports the average, the weights the stage would have ended with
    from deepv2cd.models import DeepV2cD
    from deepv2cd.train.state import export_latest

    halfway = tmp_path / "halfway"
    assert Trainer(averaged_cfg, halfway, show_progress=False, stop_after=2).run() is None
    exported = DeepV2cD.from_pretrained(export_latest(halfway, tmp_path / "exported"))
    assert exported.training_record["weights"] == "average"
    for k, v in _floats(exported.state_dict()).items():
        torch.testing.assert_close(v, a2[k], rtol=1e-5, atol=1e-6)
    assert Path(f"{tmp_path / 'exported'}.json").is_file()
