"""``ModelConfig``: every architectural number of DeepV2cD in one frozen, JSON-serialisable dataclass.

Depths are given in metres (``min_depth``, ``max_depth``, ``init_depth``); the networks work in the
internal unit ``metres * depth_scale`` (0.1 for driving, as DeepV2D does for KITTI), in which the
paper's constants keep their meaning: sigma's ``s = 2`` and ``eps = 0.25`` and the Gauss-Newton
damping ``lambda_ep = 100``.

Example:
    >>> cfg = ModelConfig.preset("cpu")
    >>> cfg2 = ModelConfig.from_dict(cfg.to_dict())
    >>> cfg2 == cfg
    True
    >>> import dataclasses
    >>> dataclasses.replace(cfg, uncertainty_head=False).uncertainty_head
    False
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, fields
from typing import Any

NORMS = ("batch", "batch-shift", "group", "none")
VOLUME_MODES = ("avg", "concat")


# ModelConfig fields that only change what ``predict`` does with the networks' outputs
INFERENCE_SETTINGS = ("photometric_refinement", "sigma_weighted_refinement", "refinement_scale",
                      "depth_after_refinement", "sigma_calibration")


@dataclass(frozen=True)
class ModelConfig:
    """Architecture and inference settings (defaults: the ``paper`` preset, the paper's text).

    The defaults are the networks the paper describes: DeepV2D's average-pooling stereo network
    and pairwise pose regressor (the structure of DeepV2D's NYU configuration) at the KITTI size,
    plus the uncertainty head. DeepV2D's own KITTI model concatenates the views and stacks the
    frames for the pose regressor: ``preset("deepv2d-kitti")``. ``docs/model.md`` tabulates every
    reference setting against both presets.

    Attributes:
        height, width: network input size; ``predict`` resizes other sizes to it. Both must be
            multiples of :attr:`size_multiple`.
        frames: clip length N used in training (any N >= 2 works at inference).
        depth_bins: D, the number of depth hypotheses, linear from ``min_depth`` to ``max_depth``.
        min_depth, max_depth: hypothesis range in metres.
        depth_scale: internal unit = metres * depth_scale.
        init_depth: the constant depth (metres) that coupled inference starts from.
        iterations: motion/depth alternations of ``predict`` (the paper uses 5; DeepV2D 8).
        photometric_refinement: in ``predict``, after the last iteration, refine the neighbours'
            poses by direct alignment of the grey levels through the final depth
            (:func:`deepv2cd.geometry.refine_poses_photometric`), so the poses returned explain
            the pixels to a fraction of a pixel; the depth is unchanged. Not part of the paper's
            method (off in its presets); the shipped driving and indoor models turn it on.
        sigma_weighted_refinement: weigh each keyframe pixel in that refinement by its learned
            uncertainty, ``uncertainty_weights(sigma / depth)`` (pixels whose depth is likely wrong
            pull the poses less). Models without the uncertainty head weigh every pixel alike:
            weighting by the entropy instead did not help DeepV2D's poses.
        refinement_scale: ``predict`` aligns the frames for that refinement at up to this many
            times the network's size (never above the input's; 1 = the network's size), through
            the depth and sigma resized to it, with one pyramid level more per doubling.
        depth_after_refinement: after that refinement, run the depth network once more with the
            refined poses, so the depth and sigma returned are those of the poses returned (off
            in every shipped model: it does not pay overall). Test splits, shipped weights: SynthRoom
            abs rel 0.164 -> 0.158 on 5-frame clips and 0.193 -> 0.176 on 3-frame ones, but 0.182
            -> 0.185 on two views and sigma's calibration error 0.012 -> 0.035; SynthDrive 0.0857
            -> 0.0859; the real drive's still validation frames 0.121 -> 0.128.
        uncertainty_head: add the DeepV2cD uncertainty head; False gives plain DeepV2D.
        sigma_scale, sigma_eps: ``sigma = s (1 - f) + eps`` in the internal unit.
        sigma_calibration: a factor on the sigma ``predict`` returns, fitted after training on
            held-out clips by ``deepv2cd calibrate`` so that sigma is the scale of a calibrated
            Laplace distribution of the depth error (its median right); 1 = as trained. Training
            and the losses never see it.
        uncertainty_dim, uncertainty_layers: width and number of 3x3x3 conv layers of the head.
        depth_stem_dim, depth_stem_blocks: depth encoder at 1/2 resolution (7x7 conv, residual blocks).
        depth_encoder_dim, depth_encoder_blocks: residual blocks at 1/4 (the first one strided).
        hg2d_count, hg2d_levels, hg2d_expand: stacked 2D hourglasses of the depth encoder
            (each level adds ``hg2d_expand`` channels).
        feature_dim: L, the depth features per pixel at 1/4 resolution.
        volume_mode: how the views enter the 3D network. ``"avg"`` (the paper's text, DeepV2D's NYU
            model): each pair (keyframe, j) gives ``2L`` channels, a 1x1x1 conv and a residual
            pair of 3x3x3 convs process it, a mean over the pairs pools them (any N >= 2).
            ``"concat"`` (DeepV2D's KITTI model): the keyframe's and every frame's warped
            features are concatenated, ``N L`` channels, and a 3x3x3 conv (no norm) maps them to
            ``volume_dim`` before the residual pair; N must then equal ``frames``.
        volume_dim: channels of the pooled cost volume and of the 3D hourglasses' outer level.
        hg3d_count, hg3d_levels, hg3d_expand: stacked 3D hourglasses; each one has a depth head.
        head_dim: width of the depth heads' 3x3x3 convs.
        depth_norm, motion_norm: normalisation in the pre-activation blocks ("batch": scale and
            shift, "batch-shift": shift only, "group", "none"). DeepV2D's depth network uses batch
            (re)normalisation with scale and shift: "batch". Its motion encoder uses TF-slim's
            default batch norm, a shift and no scale ("batch-shift"), trained with batch
            statistics in stage 1 and frozen (running statistics, shift not trained) in stage 2
            and at inference (the training stages' ``motion_bn`` does that).
        bn_momentum: running-statistics momentum of batch norm (DeepV2D: decay 0.995).
        motion_stem_dim, motion_stem_blocks, motion_feature_dim, motion_encoder_blocks: the motion
            feature encoder (as the depth encoder's stem, then a 1x1 conv to ``motion_feature_dim``).
        pose_stack_frames: the pose-initialisation CNN reads all N frames stacked (``3 N``
            channels) and regresses the ``N - 1`` motions at once (DeepV2D's KITTI
            ``STACK_FRAMES``; N must then equal ``frames``); False: one pair at a time (any N).
        pose_dims: widths of the pose-initialisation CNN's stride-2 stages.
        pose_fc_dim: width of the layer that reads the pooled ``pose_grid`` map.
        pose_grid: the last pose feature map is average-pooled to this size (DeepV2D's map at
            192 x 1088 is exactly 2 x 9, so the pooling is the identity there and any size works).
        pose_scale: the regressed tangent vectors are multiplied by this (0.01).
        flow_dims, flow_kernels: encoder widths and kernel sizes of the residual-flow U-Net (5 levels).
        flow_updates: Flow-SE3 updates per motion-network call (3), sharing weights.
        gn_steps: Gauss-Newton steps per update (2).
        lambda_ep, lambda_lm: damping ``lambda_ep I + lambda_lm diag(H)``.
        detach_updates: cut the gradient between successive Flow-SE3 updates (DeepV2D does), so
            each update learns from its own loss term.
        clip_gn_gradients: in the backward pass, zero the NaN gradients and those above 1e-3 in
            magnitude at the Gauss-Newton solve's targets and weights (DeepV2D's
            ``clip_dangerous_gradients``); the forward pass is unchanged.
    """

    # input
    height: int = 192
    width: int = 1088
    frames: int = 5
    # depth hypotheses and units
    depth_bins: int = 32
    min_depth: float = 1.0
    max_depth: float = 80.0
    depth_scale: float = 0.1
    init_depth: float = 10.0
    # coupled inference
    iterations: int = 5
    photometric_refinement: bool = False
    sigma_weighted_refinement: bool = True
    refinement_scale: float = 2.0
    depth_after_refinement: bool = False
    # uncertainty head (DeepV2cD)
    uncertainty_head: bool = True
    sigma_scale: float = 2.0
    sigma_eps: float = 0.25
    sigma_calibration: float = 1.0
    uncertainty_dim: int = 32
    uncertainty_layers: int = 4
    # depth network
    depth_stem_dim: int = 32
    depth_stem_blocks: int = 3
    depth_encoder_dim: int = 64
    depth_encoder_blocks: int = 4
    hg2d_count: int = 2
    hg2d_levels: int = 4
    hg2d_expand: int = 64
    feature_dim: int = 32
    volume_mode: str = "avg"
    volume_dim: int = 32
    hg3d_count: int = 2
    hg3d_levels: int = 4
    hg3d_expand: int = 48
    head_dim: int = 32
    depth_norm: str = "batch"
    bn_momentum: float = 0.005
    # motion network
    motion_stem_dim: int = 32
    motion_stem_blocks: int = 3
    motion_feature_dim: int = 64
    motion_encoder_blocks: int = 4
    motion_norm: str = "batch-shift"
    pose_stack_frames: bool = False
    pose_dims: tuple[int, ...] = (32, 64, 128, 256, 256, 256)
    pose_fc_dim: int = 512
    pose_grid: tuple[int, int] = (2, 9)
    pose_scale: float = 0.01
    flow_dims: tuple[int, ...] = (32, 64, 128, 256, 512)
    flow_kernels: tuple[int, ...] = (7, 5, 3, 3, 3)
    flow_updates: int = 3
    gn_steps: int = 2
    lambda_ep: float = 100.0
    lambda_lm: float = 1e-4
    detach_updates: bool = True
    clip_gn_gradients: bool = True

    def __post_init__(self) -> None:
        # JSON turns tuples into lists: accept them and store tuples, so configs compare equal
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, list):
                object.__setattr__(self, f.name, tuple(value))
        self._validate()

    # ----------------------------------------------------------------------------------------------
    def _validate(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in fields(self):
            value = getattr(self, f.name)
            kind = hints[f.name]
            if kind is bool:
                ok = isinstance(value, bool)
            elif kind is int:
                ok = isinstance(value, int) and not isinstance(value, bool)
            elif kind is float:
                ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            elif kind is str:
                ok = isinstance(value, str)
            else:  # tuples of ints
                ok = isinstance(value, tuple) and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
            if not ok:
                raise ValueError(f"ModelConfig.{f.name}: expected {_type_name(kind)}, got {value!r}")

        def need(cond: bool, msg: str) -> None:
            if not cond:
                raise ValueError(f"ModelConfig.{msg}")

        positive_ints = [
            "frames", "depth_bins", "uncertainty_dim", "uncertainty_layers", "depth_stem_dim",
            "depth_encoder_dim", "depth_encoder_blocks", "feature_dim", "volume_dim", "hg3d_count",
            "hg3d_levels", "head_dim", "motion_stem_dim", "motion_feature_dim", "motion_encoder_blocks",
            "pose_fc_dim", "flow_updates", "gn_steps", "iterations", "hg2d_levels",
        ]
        for name in positive_ints:
            need(getattr(self, name) >= 1, f"{name}: expected a positive integer, got {getattr(self, name)}")
        for name in ["depth_stem_blocks", "motion_stem_blocks", "hg2d_count", "hg2d_expand", "hg3d_expand"]:
            need(getattr(self, name) >= 0, f"{name}: expected >= 0, got {getattr(self, name)}")
        need(self.frames >= 2, f"frames: a clip needs at least 2 frames, got {self.frames}")
        need(self.depth_bins >= 2, f"depth_bins: expected >= 2, got {self.depth_bins}")
        need(0 < self.min_depth < self.max_depth,
             f"min_depth, max_depth: expected 0 < min_depth < max_depth, got {self.min_depth}, {self.max_depth}")
        need(self.depth_scale > 0, f"depth_scale: expected > 0, got {self.depth_scale}")
        need(self.init_depth > 0, f"init_depth: expected > 0, got {self.init_depth}")
        need(self.sigma_scale > 0 and self.sigma_eps > 0,
             f"sigma_scale, sigma_eps: expected > 0, got {self.sigma_scale}, {self.sigma_eps}")
        need(self.sigma_calibration > 0, f"sigma_calibration: expected > 0, got {self.sigma_calibration}")
        need(self.refinement_scale >= 1, f"refinement_scale: expected >= 1, got {self.refinement_scale}")
        need(self.uncertainty_layers >= 2, f"uncertainty_layers: expected >= 2, got {self.uncertainty_layers}")
        need(self.depth_norm in NORMS, f"depth_norm: expected one of {NORMS}, got {self.depth_norm!r}")
        need(self.motion_norm in NORMS, f"motion_norm: expected one of {NORMS}, got {self.motion_norm!r}")
        need(self.volume_mode in VOLUME_MODES,
             f"volume_mode: expected one of {VOLUME_MODES}, got {self.volume_mode!r}")
        need(0 < self.bn_momentum <= 1, f"bn_momentum: expected in (0, 1], got {self.bn_momentum}")
        need(len(self.pose_dims) >= 2 and min(self.pose_dims) >= 1,
             f"pose_dims: expected >= 2 positive widths, got {self.pose_dims}")
        need(len(self.pose_grid) == 2 and min(self.pose_grid) >= 1,
             f"pose_grid: expected (rows, cols) >= 1, got {self.pose_grid}")
        need(len(self.flow_dims) == 5 and min(self.flow_dims) >= 1,
             f"flow_dims: expected 5 positive widths, got {self.flow_dims}")
        need(len(self.flow_kernels) == 5 and all(k % 2 == 1 for k in self.flow_kernels),
             f"flow_kernels: expected 5 odd kernel sizes, got {self.flow_kernels}")
        need(self.lambda_ep >= 0 and self.lambda_lm >= 0,
             f"lambda_ep, lambda_lm: expected >= 0, got {self.lambda_ep}, {self.lambda_lm}")
        need(self.depth_bins % 2 ** self.hg3d_levels == 0,
             f"depth_bins: the 3D hourglasses halve D {self.hg3d_levels} times, so D must be a multiple "
             f"of {2 ** self.hg3d_levels}, got {self.depth_bins}")
        m = self.size_multiple
        need(self.height % m == 0 and self.width % m == 0,
             f"height, width: expected multiples of {m} (1/4 resolution, halved by the hourglasses), "
             f"got {self.height} x {self.width}")

    # ----------------------------------------------------------------------------------------------
    @property
    def size_multiple(self) -> int:
        """Image sizes the networks divide exactly: features at 1/4, then ``levels`` 2x poolings."""
        return 4 * 2 ** max(self.hg2d_levels if self.hg2d_count > 0 else 0, self.hg3d_levels)

    @property
    def size(self) -> tuple[int, int]:
        """``(height, width)``."""
        return self.height, self.width

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples become lists)."""
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        """Inverse of :meth:`to_dict`; missing keys take the defaults, unknown keys are an error."""
        if not isinstance(data, dict):
            raise ValueError(f"ModelConfig.from_dict: expected a dict, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        for key in data:
            if key not in known:
                raise ValueError(f"ModelConfig: unknown key {key!r}")
        return cls(**data)

    @classmethod
    def preset(cls, name: str) -> ModelConfig:
        """Named configurations.

        - ``"paper"``: the networks as the paper's text describes them (192 x 1088, N = 5, D = 32,
          L = 32, two 2D and two 3D hourglasses of 4 levels, average pooling over the pairs, a
          pairwise pose regressor) plus the uncertainty head, about 46 M parameters. This is the
          structure of DeepV2D's NYU model at the KITTI size, not DeepV2D's KITTI model.
        - ``"deepv2d-kitti"``: DeepV2D's KITTI model (``cfgs/kitti.yaml``): the views concatenated
          into the cost volume (5 x 32 = 160 channels, a 3x3x3 conv to 48, hourglasses of width
          48 adding 48 per level) and one pose regressor on the 5 stacked frames; motion
          13,896,124 and depth 36,652,018 parameters as DeepV2D's, plus the uncertainty head
          (``replace(uncertainty_head=False)`` is exactly DeepV2D). N is fixed to 5.
        - ``"cpu"``: the paper structure at 64 x 192 with reduced widths and one hourglass level
          less, sized so that one training step takes a fraction of a second on 2 CPU cores
          (docs/model.md gives the measured times); its motion encoder has no batch norm.
        - ``"cpu-indoor"``: the ``cpu`` networks at 96 x 128 (4:3, the same pixel count) with depth
          hypotheses from 0.2 to 10 m, for hand-held indoor video.
        """
        if name == "paper":
            return cls()
        if name == "deepv2d-kitti":
            return cls(volume_mode="concat", volume_dim=48, hg3d_expand=48, head_dim=32,
                       uncertainty_dim=32, pose_stack_frames=True)
        if name == "cpu":
            return cls(
                height=64, width=192, frames=5,
                uncertainty_dim=16,
                depth_stem_dim=16, depth_encoder_dim=32, hg2d_levels=3, hg2d_expand=16,
                feature_dim=16, volume_dim=16, hg3d_levels=3, hg3d_expand=8, head_dim=16,
                bn_momentum=0.05,
                motion_norm="none",
                motion_stem_dim=16, motion_feature_dim=32,
                pose_dims=(16, 32, 48, 64, 64, 64), pose_fc_dim=128, pose_grid=(1, 2),
                flow_dims=(16, 32, 48, 64, 96),
            )
        if name == "cpu-indoor":
            # the cpu networks on 4:3 frames at the indoor depth range of DeepV2D's NYU / ScanNet
            # models; depth_scale 1 keeps the internal depths (0.2-10) near the driving ones (0.1-8),
            # so the networks and their Gauss-Newton damping see the numbers they were built for
            return cls.preset("cpu").replace(height=96, width=128, min_depth=0.2, max_depth=10.0, depth_scale=1.0,
                                             init_depth=2.0)
        raise ValueError(f"ModelConfig.preset: unknown preset {name!r}, expected 'paper', 'deepv2d-kitti', 'cpu' "
                         "or 'cpu-indoor'")

    def replace(self, **changes: Any) -> ModelConfig:
        """``dataclasses.replace(self, **changes)``."""
        return dataclasses.replace(self, **changes)


def _type_name(kind: Any) -> str:
    return getattr(kind, "__name__", None) or str(kind).replace("typing.", "")
