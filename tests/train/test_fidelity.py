"""Training as DeepV2D does it: cache geometry, gradient schedule, semi-supervision, GN gradient guard,
batch-norm schedule, TensorFlow's RMSProp and the schedules (each against an independent expectation)."""

import math
from dataclasses import replace

import pytest
import torch

from deepv2cd import losses as L
from deepv2cd.data import collate
from deepv2cd.data.synthdrive import SynthDrive
from deepv2cd.geometry.gradients import clip_dangerous_gradients
from deepv2cd.models import DeepV2cD, ModelConfig
from deepv2cd.models.layers import ShiftBatchNorm
from deepv2cd.train import Trainer, load_config
from deepv2cd.train import trainer as trainer_module
from deepv2cd.train.augment import flip_clip
from deepv2cd.train.cache import PredictionCache, store_predictions
from deepv2cd.train.config import StageConfig, TrainConfig
from deepv2cd.train.optim import TFRMSprop, l2_weight_terms
from deepv2cd.train.schedule import learning_rate_factor
from deepv2cd.train.steps import gt_depth_probability, joint_step, motion_network_depth

SIZE = (32, 64)


@pytest.fixture(scope="module")
def clip():
    return SynthDrive.split("train", frames=3, size=SIZE, gt="dense")[0]


@pytest.fixture
def model():
    torch.manual_seed(0)
    return DeepV2cD(ModelConfig.preset("cpu").replace(height=SIZE[0], width=SIZE[1], frames=3)).train()


# --- 1. prediction cache in the clip's original geometry ----------------------------------------
def test_cached_depth_of_a_flipped_clip_lines_up_with_the_flipped_view(tmp_path, clip):
    flipped = flip_clip(clip)
    gt_flipped, gt_mirror = flipped.depth, clip.depth
    valid = (gt_flipped > 0) & (gt_mirror > 0)
    assert (gt_flipped - gt_mirror)[valid].abs().mean() > 1.0  # the scene is not left-right symmetric

    cache = PredictionCache(tmp_path)
    # a perfect prediction made while training on the mirrored view, stored as the trainer does
    store_predictions(cache, [flipped.meta], gt_flipped[None], step=1)
    stage = StageConfig(kind="joint", gt_depth_decay_steps=1)  # p(ground truth) ~ 0: the cache is used
    fed, parts = motion_network_depth(None, collate([flipped]), stage, step=1000,
                                      gen=torch.Generator().manual_seed(0), cache=cache)
    assert parts["cache_used"] == 1
    err_view = (fed[0] - gt_flipped)[valid].abs().mean()
    err_mirror = (fed[0] - gt_mirror)[valid].abs().mean()
    assert err_view < 0.05 * err_mirror, (err_view, err_mirror)
    # and the same entry fed to the un-flipped clip is that clip's depth
    fed_plain, _ = motion_network_depth(None, collate([clip]), stage, 1000, torch.Generator().manual_seed(0), cache)
    assert (fed_plain[0] - gt_mirror)[valid].abs().mean() < 0.05 * err_mirror


def test_ground_truth_probability_is_deepv2d_schedule():
    T = 1000
    for t in (0, 100, 177, 500, 1000, 1500):
        assert gt_depth_probability(t, T) == pytest.approx(min(1.0, 2 * 0.02 ** (t / T)))
    assert gt_depth_probability(176, T) == 1.0 and gt_depth_probability(179, T) < 1.0  # 2 * 0.02^x = 1
    assert StageConfig(steps=120000).gt_depth_decay == 96000  # DeepV2D: T = 0.8 * iterations


# --- 2. the depth loss reaches the motion network only after pose_grad_after ----------------------
def _depth_only_weights():
    return replace(TrainConfig().loss, flow=0.0, residual=0.0, confidence=0.0, target=0.0)


def _motion_grads(model, batch, stage, step):
    config = TrainConfig(loss=_depth_only_weights())
    model.zero_grad(set_to_none=True)
    result = joint_step(model, batch, stage, config, torch.Generator().manual_seed(1), step, None)
    result.loss.backward()
    grads = [p.grad for p in model.motion.parameters()]
    depth_grads = [p.grad for p in model.depth.parameters()]
    assert any(g is not None and g.abs().sum() > 0 for g in depth_grads)
    return sum(0.0 if g is None else float(g.abs().sum()) for g in grads), result


def test_depth_loss_reaches_the_motion_network_only_after_the_switch(model, clip):
    batch = collate([clip])
    stage = StageConfig(kind="joint", pose_grad_after=5)
    before, r0 = _motion_grads(model, batch, stage, step=4)
    after, r1 = _motion_grads(model, batch, stage, step=5)
    assert before == 0.0
    assert after > 0.0
    assert r0.parts["pose_grad"] == 0.0 and r1.parts["pose_grad"] == 1.0
    # ground-truth poses for the depth network (an explicit option): no gradient path either
    gt_poses, _ = _motion_grads(model, batch, replace(stage, depth_gt_poses=True), step=50)
    assert gt_poses == 0.0


def test_joint_stage_perturbs_the_initial_poses(model, clip):
    batch = collate([clip])
    config = TrainConfig()
    seen = []
    original = model.motion_only

    def spy(*args, **kwargs):
        seen.append(kwargs.get("pose_perturbation"))
        return original(*args, **kwargs)

    model.motion_only = spy
    delta = torch.tensor([0.1, 0.2, 0.3, 0.01, 0.02, 0.03])
    for scale in (1.0, 2.0):
        stage = StageConfig(kind="joint", pose_noise=tuple((scale * delta).tolist()))
        joint_step(model, batch, stage, config, torch.Generator().manual_seed(0), 0, None)
    first, second = seen
    assert first.shape == (1, 3, 6) and first.abs().min() > 0
    # exp(delta * N(0, 1)): the same draws, scaled by delta
    assert torch.allclose(second, 2.0 * first, atol=1e-6)
    assert torch.allclose(first / delta, second / (2 * delta), atol=1e-5)


# --- 3. semi-supervised stages read no depth ground truth -------------------------------------------
@pytest.mark.parametrize("missing", [float("nan"), 0.0])
def test_semi_stage_trains_on_clips_without_depth(model, clip, missing, tmp_path):
    no_depth = replace(clip, depth=torch.full_like(clip.depth, missing), depth_dense=None)
    batch = collate([no_depth])
    stage = StageConfig(kind="joint", mode="semi", pose_grad_after=0)
    cache = PredictionCache(tmp_path)
    for step in range(2):
        model.zero_grad(set_to_none=True)
        result = joint_step(model, batch, stage, TrainConfig(), torch.Generator().manual_seed(step), step, cache)
        assert torch.isfinite(result.loss), result.parts
        result.loss.backward()
        assert all(p.grad is None or torch.isfinite(p.grad).all() for p in model.parameters())
        assert result.parts["gt_depth_input"] == 0.0
        store_predictions(cache, batch.meta, result.depth, step)
    assert result.parts["cache_used"] == 1.0  # the second step fed last step's own prediction


def test_semi_motion_input_is_the_models_own_depth_not_the_lidar(model, clip):
    batch = collate([clip])
    stage = StageConfig(kind="joint", mode="semi")
    stats = [b.clone() for name, b in model.depth.named_buffers() if "running" in name]
    fed, _ = motion_network_depth(model, batch, stage, 0, torch.Generator().manual_seed(0), None)
    after = [b for name, b in model.depth.named_buffers() if "running" in name]
    assert all(torch.equal(x, y) for x, y in zip(stats, after))  # the extra pass moves no statistics
    assert model.depth.training  # and the mode is restored
    model.depth.eval()
    with torch.no_grad():
        own = model.depth_only(batch.images, batch.poses, batch.intrinsics).depth[0].depth / model.config.depth_scale
    model.depth.train()
    assert torch.allclose(fed, own, atol=1e-5)
    assert not torch.allclose(fed, L.fill_depth(batch.depth), atol=1e-1)


def test_a_semi_run_on_a_data_set_without_depth_finishes(tmp_path, make_config, monkeypatch):
    original = trainer_module.Trainer._dataset

    def without_depth(self, stage, split, limit):
        data = original(self, stage, split, limit)

        class NoDepth(torch.utils.data.Dataset):
            def __len__(self):
                return len(data)

            def __getitem__(self, i):
                c = data[i]
                return replace(c, depth=torch.full_like(c.depth, float("nan")), depth_dense=None)

        return NoDepth()

    monkeypatch.setattr(trainer_module.Trainer, "_dataset", without_depth)
    stage = {"name": "semi", "kind": "joint", "mode": "semi", "data": "synthdrive", "train_clips": 2, "steps": 3,
             "batch_size": 1, "pose_grad_after": 1}
    cfg = load_config(make_config([stage], val_clips=2, augment={"color": False, "flip": True}))
    trainer = Trainer(cfg, tmp_path / "run", show_progress=False)
    with pytest.warns(UserWarning, match="no depth ground truth"):
        assert trainer.run() is not None
    assert trainer.skipped_steps == 0


# --- 4. DeepV2D's clip_dangerous_gradients ---------------------------------------------------------
def test_dangerous_gradients_rule_on_hand_values():
    x = torch.zeros(7, requires_grad=True)
    g = torch.tensor([5e-4, -2e-3, float("nan"), -1e-3, 1.0, 0.0, 1.0001e-3])
    clip_dangerous_gradients(x).backward(g)
    expected = torch.tensor([5e-4, 0.0, 0.0, -1e-3, 0.0, 0.0, 0.0])
    assert torch.equal(x.grad, expected)
    y = torch.randn(5)
    assert torch.equal(clip_dangerous_gradients(y), y)  # identity forward


def test_motion_network_guards_the_solve_inputs(clip):
    batch = collate([clip])
    grads = {}
    for on in (True, False):
        torch.manual_seed(0)
        cfg = ModelConfig.preset("cpu").replace(height=SIZE[0], width=SIZE[1], frames=3, clip_gn_gradients=on)
        model = DeepV2cD(cfg)
        leaves = []

        def override(update, coords, valid, leaves=leaves):
            flow = torch.full_like(coords, 0.5, requires_grad=True)
            logits = torch.zeros_like(coords, requires_grad=True)
            leaves.append((flow, logits))
            return flow, logits

        out = model.motion_only(batch.images, L.fill_depth(batch.depth), None, batch.intrinsics,
                                flow_override=override).motion[0]
        (out.final_poses[:, 1:, :3, 3].sum() * 100).backward()
        flow, logits = leaves[-1]
        grads[on] = (flow.grad, logits.grad)
    big = max(float(grads[False][0].abs().max()), float(grads[False][1].abs().max()))
    assert big > 1e-3  # without the guard some gradients exceed the bound
    for g in grads[True]:
        assert float(g.abs().max()) <= 1e-3
    kept = grads[False][0].abs() <= 1e-3
    assert torch.allclose(grads[True][0][kept], grads[False][0][kept])  # small ones pass unchanged


# --- 5. motion batch norm, optimiser, schedules, L2 --------------------------------------------------
def test_motion_batch_norm_trains_in_stage_one_and_is_frozen_after(tmp_path, make_config, monkeypatch):
    stages = [{"name": "motion", "kind": "motion", "data": "synthdrive", "train_clips": 2, "steps": 3,
               "batch_size": 2, "lr_motion": 1e-2},
              {"name": "joint", "kind": "joint", "data": "synthdrive", "train_clips": 2, "steps": 3,
               "batch_size": 2, "pose_grad_after": 0}]
    cfg = load_config(make_config(stages, model={"motion_norm": "batch-shift"}, optimizer="adam"))
    trainer = Trainer(cfg, tmp_path / "run", show_progress=False)
    norms = [m for m in trainer.model.motion.modules() if isinstance(m, ShiftBatchNorm)]
    assert len(norms) == 14  # 7 residual blocks of 2 pre-activation convs

    def snapshot():
        return [(m.bias.detach().clone(), m.norm.running_mean.clone()) for m in norms]

    states, original = {}, trainer._run_stage

    def spy(s_index, stage, *args):
        states[f"before-{stage.name}"] = snapshot()
        out = original(s_index, stage, *args)
        states[f"after-{stage.name}"] = snapshot()
        return out

    trainer._run_stage = spy
    trainer.run()
    moved = lambda a, b: any(not torch.equal(x, y) for (x, _), (y, _) in zip(a, b))  # noqa: E731
    stats_moved = lambda a, b: any(not torch.equal(x, y) for (_, x), (_, y) in zip(a, b))  # noqa: E731
    assert moved(states["before-motion"], states["after-motion"])
    assert stats_moved(states["before-motion"], states["after-motion"])
    assert not moved(states["before-joint"], states["after-joint"])
    assert not stats_moved(states["before-joint"], states["after-joint"])


def test_tf_rmsprop_against_the_closed_form():
    torch.manual_seed(0)
    w0 = torch.randn(5, dtype=torch.float64)
    grads = [torch.randn(5, dtype=torch.float64) for _ in range(4)]
    w = torch.nn.Parameter(w0.clone())
    opt = TFRMSprop([w], lr=0.01, decay=0.9, momentum=0.0, eps=1e-10)
    ms, ref = torch.ones(5, dtype=torch.float64), w0.clone()
    for g in grads:
        w.grad = g.clone()
        opt.step()
        ms = 0.9 * ms + 0.1 * g**2
        ref = ref - 0.01 * g / torch.sqrt(ms + 1e-10)
    assert torch.allclose(w.detach(), ref, atol=1e-12)
    # the first step is small (mean square starts at 1), unlike PyTorch's RMSprop (starts at 0)
    v = torch.nn.Parameter(w0.clone())
    torch_opt = torch.optim.RMSprop([v], lr=0.01, alpha=0.9)
    v.grad = grads[0].clone()
    torch_opt.step()
    tf_first = 0.01 * grads[0].abs() / torch.sqrt(0.9 + 0.1 * grads[0] ** 2)
    assert torch.allclose((v.detach() - w0).abs(), 0.01 / math.sqrt(0.1) * torch.ones(5, dtype=torch.float64),
                          rtol=1e-4)
    assert (tf_first < (v.detach() - w0).abs()).all()


def test_learning_rate_schedules():
    stage1 = StageConfig(kind="motion", steps=20000, lr_decay=0.5, lr_decay_every=5000)
    assert [learning_rate_factor(stage1, t) for t in (0, 4999, 5000, 14999, 15000)] == [1, 1, 0.5, 0.25, 0.125]
    stage2 = StageConfig(kind="joint", steps=120000)
    assert learning_rate_factor(stage2, 95999) == 1.0 and learning_rate_factor(stage2, 96000) == 0.2


def test_l2_terms_against_a_hand_sum(model):
    flow_w = sum(float((m.weight.detach()**2).sum()) for m in model.motion.flownet.modules()
                 if isinstance(m, (torch.nn.Conv2d, torch.nn.ConvTranspose2d)))
    all_w = sum(float((m.weight.detach()**2).sum()) for m in model.modules()
                if isinstance(m, (torch.nn.Conv2d, torch.nn.Conv3d, torch.nn.ConvTranspose2d)))
    expected = 0.5 * 5e-4 * flow_w + 0.5 * 5e-5 * (all_w - flow_w)
    assert float(l2_weight_terms(model).detach()) == pytest.approx(expected, rel=1e-5)


def test_removed_settings_are_named_with_their_replacement(make_config):
    path = make_config([{"name": "j", "kind": "joint", "gt_pose_fraction": 0.1}])
    with pytest.raises(ValueError, match="gt_pose_fraction: no longer a setting.*pose_grad_after"):
        load_config(path)
