"""The training loop: stages learn, runs resume exactly, bad steps never reach the weights."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from deepv2cd.train import Trainer, load_config
from deepv2cd.train import trainer as trainer_module

MOTION = {"name": "motion", "kind": "motion", "data": "synthdrive", "train_clips": 2, "steps": 12, "batch_size": 1}
JOINT = {"name": "joint", "kind": "joint", "data": "synthdrive", "train_clips": 2, "steps": 12, "batch_size": 1,
         "pose_grad_after": 6}


def _losses(monkeypatch, name):
    seen = []
    original = getattr(trainer_module, name)

    def spy(*args, **kwargs):
        result = original(*args, **kwargs)
        seen.append(float(result.loss.detach()))
        return result

    monkeypatch.setattr(trainer_module, name, spy)
    return seen


@pytest.mark.parametrize("stage,step_fn,ratio,size", [
    # one clip, no pose noise: the motion network's flow error falls slowly (its residual flow
    # must be learned first) and needs 1/4-resolution maps of some size; the depth L1 falls fast
    ({**MOTION, "train_clips": 1, "pose_noise": [0, 0, 0, 0, 0, 0]}, "motion_step", 0.97, (64, 128)),
    ({**JOINT, "train_clips": 1}, "joint_step", 0.8, (32, 64)),
])
def test_each_stage_reduces_its_loss_on_a_fixed_set(tmp_path, make_config, monkeypatch, stage, step_fn, ratio,
                                                     size):
    stage = {**stage, "steps": 16, "lr_depth": 1e-3, "lr_motion": 1e-3}
    cfg = load_config(make_config([stage], augment={"color": False, "flip": False}, optimizer="adam",
                                  model={"height": size[0], "width": size[1]}))
    seen = _losses(monkeypatch, step_fn)
    model_path = Trainer(cfg, tmp_path / "run", show_progress=False).run()
    assert model_path is not None and Path(f"{model_path}.safetensors").is_file()
    first, last = sum(seen[:2]) / 2, sum(seen[-4:]) / 4
    assert last < ratio * first, (first, last)


def _weights(path):
    return load_file(f"{path}.safetensors")


def test_uncertainty_stage_trains_the_head_alone(tmp_path, make_config, monkeypatch):
    # a joint stage first, so that the depth network's volume is not random, then the head alone
    # from those weights: its focal loss falls while every other tensor, the batch-norm running
    # statistics included, stays bit-identical
    common = {"augment": {"color": False, "flip": False}, "optimizer": "adam"}
    first = Trainer(load_config(make_config([{**JOINT, "train_clips": 1, "steps": 4}], **common)),
                    tmp_path / "joint", show_progress=False).run()
    stage = {"name": "sigma", "kind": "uncertainty", "data": "synthdrive", "train_clips": 1, "steps": 16,
             "batch_size": 1, "lr_depth": 3e-3, "lr_motion": 1.0}  # lr_motion is not used by this kind
    seen = _losses(monkeypatch, "uncertainty_step")
    cfg = load_config(make_config([stage], init=str(first), **common))
    second = Trainer(cfg, tmp_path / "sigma", show_progress=False).run()
    before, after = _weights(first), _weights(second)
    assert before.keys() == after.keys()
    head = [k for k in before if k.startswith("depth.uncertainty.")]
    assert head and any(not torch.equal(before[k], after[k]) for k in head if before[k].is_floating_point())
    changed = [k for k in before if not k.startswith("depth.uncertainty.") and not torch.equal(before[k], after[k])]
    assert changed == []
    # (a 4-step network: sigma soon reaches the best spread it can give, hence the small margin)
    assert sum(seen[-4:]) / 4 < 0.99 * sum(seen[:2]) / 2, seen


def test_uncertainty_stage_bad_configs(make_config):
    stage = {"name": "sigma", "kind": "uncertainty", "data": "synthdrive"}
    with pytest.raises(ValueError, match="stages.0.kind: 'uncertainty' trains the uncertainty head, and this model "
                                         "has none"):
        load_config(make_config([stage], model={"uncertainty_head": False}))
    with pytest.raises(ValueError, match="stages.0.mode: an uncertainty stage learns sigma from depth ground truth"):
        load_config(make_config([{**stage, "mode": "semi"}]))


def test_killed_run_resumes_to_the_same_weights(tmp_path, make_config):
    config = make_config([{**MOTION, "steps": 4}, {**JOINT, "steps": 6}])
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "deepv2cd", "train", "--config", config, "--no-progress"]
    subprocess.run(cmd + ["--out", str(tmp_path / "full")], check=True, env=env, capture_output=True)

    out = tmp_path / "killed"
    proc = subprocess.Popen(cmd + ["--out", str(out)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    latest = out / "checkpoints" / "latest"
    deadline = time.time() + 240
    # kill once a checkpoint of the second stage exists, mid-way through the run
    while time.time() < deadline:
        if latest.is_file() and latest.read_text().strip() >= "state-00000006":
            break
        if proc.poll() is not None:
            pytest.fail("the run ended before it could be killed")
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "model.safetensors").exists()
    resumed = subprocess.run(cmd + ["--out", str(out), "--resume"], check=True, env=env, capture_output=True,
                             text=True)
    assert "resuming from step" in resumed.stderr

    a, b = _weights(tmp_path / "full" / "model"), _weights(out / "model")
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    # the last training state, written after the resume: every tensor (weights, random state) and
    # every random state of the JSON part equal, byte for byte
    full_state, killed_state = (p / "checkpoints" / (p / "checkpoints" / "latest").read_text().strip()
                                for p in (tmp_path / "full", out))
    assert full_state.name == killed_state.name
    ta, tb = load_file(f"{full_state}.safetensors"), load_file(f"{killed_state}.safetensors")
    assert ta.keys() == tb.keys() and "rng.torch" in ta
    for k in ta:
        assert torch.equal(ta[k], tb[k]), k
    ja, jb = (json.loads(Path(f"{p}.json").read_text()) for p in (full_state, killed_state))
    assert ja["random"] == jb["random"]
    for key in ("stage", "step_in_stage", "global_step", "cache_index", "skipped_steps"):
        assert ja["info"][key] == jb["info"][key], key


def test_nan_loss_is_skipped_and_weights_unchanged(tmp_path, make_config, monkeypatch):
    cfg = load_config(make_config([{**MOTION, "steps": 1}], augment={"color": False, "flip": False}))
    original = trainer_module.motion_step

    def poisoned(*args, **kwargs):
        result = original(*args, **kwargs)
        result.loss = result.loss * float("nan")
        return result

    monkeypatch.setattr(trainer_module, "motion_step", poisoned)
    trainer = Trainer(cfg, tmp_path / "run", show_progress=False)
    before = {k: v.clone() for k, v in trainer.model.state_dict().items()}
    with pytest.warns(UserWarning, match="non-finite"):
        trainer.run()
    after = trainer.model.state_dict()
    assert trainer.skipped_steps == 1
    assert all(torch.equal(before[k], after[k]) for k in before)


def test_bad_inputs(tmp_path, make_config):
    with pytest.raises(ValueError, match="stages.0.stepz: unknown setting"):
        load_config(make_config([MOTION]), ["stages.0.stepz=3"])
    with pytest.raises(ValueError, match="bogus: unknown setting"):
        load_config(make_config([MOTION]), ["bogus=1"])
    with pytest.raises(FileNotFoundError, match="config file not found"):
        load_config(tmp_path / "missing.yaml")
    cfg = load_config(make_config([{**MOTION, "data": "vkitti2", "root": str(tmp_path / "nowhere")}]))
    with pytest.raises((ValueError, FileNotFoundError), match="nowhere"):
        Trainer(cfg, tmp_path / "run_missing_root", show_progress=False).run()

    # an --out folder holding another run is never overwritten
    other = tmp_path / "other"
    other.mkdir()
    (other / "run.json").write_text('{"config": {}}')
    (other / "precious.txt").write_text("keep")
    with pytest.raises(ValueError, match="holds another run"):
        Trainer(load_config(make_config([MOTION])), other, show_progress=False)
    assert (other / "precious.txt").read_text() == "keep"


def test_cli_reports_bad_config_in_one_line(tmp_path, make_config):
    config = make_config([MOTION])
    out = subprocess.run([sys.executable, "-m", "deepv2cd", "train", "--config", config, "--set", "stages.0.kind=dance",
                          "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.strip() == ("deepv2cd train: error: stages.0.kind: expected one of "
                                  "('motion', 'joint', 'uncertainty'), got 'dance'")


def test_a_run_stopped_early_exports_its_latest_checkpoint(tmp_path, make_config):
    from deepv2cd.models import DeepV2cD
    from deepv2cd.train.state import export_latest

    cfg = load_config(make_config([{**MOTION, "steps": 4}]))
    trainer = Trainer(cfg, tmp_path / "run", show_progress=False, stop_after=2)
    assert trainer.run() is None
    assert not (tmp_path / "run" / "model.safetensors").exists()
    path = export_latest(tmp_path / "run", tmp_path / "exported")
    model = DeepV2cD.from_pretrained(path)
    assert model.training_record["steps"] == 2 and model.training_record["stopped_early"]
    ours = trainer.model.state_dict()
    assert all(torch.equal(v, ours[k]) for k, v in model.state_dict().items())
    with pytest.raises(FileNotFoundError, match="no run with a checkpoint"):
        export_latest(tmp_path / "nothing", tmp_path / "x")
    # a new run can start from those weights (sequential data sets as separate runs)
    follow = load_config(make_config([{**JOINT, "steps": 1}], init=str(path)))
    follower = Trainer(follow, tmp_path / "follow", show_progress=False)
    start = follower.model.state_dict()
    assert all(torch.equal(v, start[k]) for k, v in model.state_dict().items())
    # the finished model's record carries the record of the weights it started from
    from deepv2cd.train.state import training_lineage

    record = DeepV2cD.from_pretrained(follower.run()).training_record
    assert record["init"]["path"] == str(path) and record["init"]["training"]["steps"] == 2
    assert [r["steps"] for r in training_lineage(record)] == [2, 1]
    from deepv2cd.cli import main

    assert main(["train", "--out", str(tmp_path / "follow"), "--release", str(tmp_path / "rel"),
                 "--description", "a tiny model"]) == 0
    released = DeepV2cD.from_pretrained(tmp_path / "rel").training_record
    assert released["description"] == "a tiny model" and released["steps"] == 3 and len(released["runs"]) == 2
    # a release can turn predict's pose refinement on: same weights and record, the one setting changed
    assert main(["train", "--out", str(tmp_path / "follow"), "--release", str(tmp_path / "rel_refine"),
                 "--refine-poses"]) == 0
    a, b = DeepV2cD.from_pretrained(tmp_path / "rel"), DeepV2cD.from_pretrained(tmp_path / "rel_refine")
    assert b.config == a.config.replace(photometric_refinement=True) and not a.config.photometric_refinement
    assert all(torch.equal(v, b.state_dict()[k]) for k, v in a.state_dict().items())
    assert b.training_record["steps"] == 3
    # and such a released (refining, calibrated) model starts a new run: inference settings may differ
    calibrated = DeepV2cD(b.config.replace(sigma_calibration=0.5))
    calibrated.load_state_dict(b.state_dict())
    calibrated.save(tmp_path / "calibrated")
    Trainer(load_config(make_config([{**JOINT, "steps": 1}], init=str(tmp_path / "calibrated"))),
            tmp_path / "from_calibrated", show_progress=False)
    assert main(["train", "--out", str(tmp_path / "run"), "--release", str(tmp_path / "rel2")]) == 2
    other = load_config(make_config([{**JOINT, "steps": 1}], init=str(path), model={"frames": 4}))
    with pytest.raises(ValueError, match="another model configuration.*differs in frames"):
        Trainer(other, tmp_path / "other", show_progress=False)
    # the networks are fully convolutional: a run at another input size starts from the same weights
    size = model.config.height * 2, model.config.width * 2
    bigger = load_config(make_config([{**JOINT, "steps": 1}], init=str(path),
                                     model={"height": size[0], "width": size[1]}))
    grown = Trainer(bigger, tmp_path / "bigger", show_progress=False)
    assert (grown.model.config.height, grown.model.config.width) == size
    assert all(torch.equal(v, grown.model.state_dict()[k]) for k, v in model.state_dict().items())
    # nor are the depth hypotheses weights: driving weights start a model of the indoor range, whose
    # hypotheses are its own (0.2-10 m), not the checkpoint's
    indoor = load_config(make_config([{**JOINT, "steps": 1}], init=str(path),
                                     model={"min_depth": 0.2, "max_depth": 10.0, "depth_scale": 1.0,
                                            "init_depth": 2.0}))
    moved = Trainer(indoor, tmp_path / "indoor", show_progress=False)
    assert all(torch.equal(v, moved.model.state_dict()[k]) for k, v in model.state_dict().items())
    values = moved.model.depth.depth_values  # internal unit: metres * depth_scale (1 here)
    assert float(values.min()) == pytest.approx(0.2) and float(values.max()) == pytest.approx(10.0)
