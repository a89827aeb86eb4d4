"""Output records of the networks (training) and of ``predict`` (public units).

Training outputs (:class:`DepthOutput`, :class:`MotionOutput`, :class:`ModelOutput`) are in the
**internal unit**: depths, sigma, hypotheses and pose translations are ``metres * depth_scale``
(the unit of the paper's loss constants). :class:`Prediction` is in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F


@dataclass
class DepthOutput:
    """One depth-network call.

    Attributes:
        depths: one ``[B, H, W]`` soft-argmax depth per 3D hourglass head (2 in the paper), the
            last one is the prediction. Internal unit.
        logits: ``[B, D, H, W]`` per head; the probability volume is ``softmax(logits, dim=1)``.
        confidence: ``[B, H, W]`` f in [0, 1] (None without the uncertainty head, and in the
            iterations of ``predict`` before the last, which nothing reads).
        sigma: ``[B, H, W]`` ``s (1 - f) + eps`` in the internal unit (None as ``confidence``).
        entropy: ``[B, H, W]`` Shannon entropy (nats) of the last probability volume (None in
            the iterations of ``predict`` before the last).
        depth_values: ``[D]`` hypotheses, internal unit.
    """

    depths: list[torch.Tensor]
    logits: list[torch.Tensor]
    confidence: torch.Tensor | None
    sigma: torch.Tensor | None
    entropy: torch.Tensor | None
    depth_values: torch.Tensor

    @property
    def depth(self) -> torch.Tensor:
        """The final depth ``[B, H, W]`` (internal unit)."""
        return self.depths[-1]

    def probabilities(self, head: int = -1) -> torch.Tensor:
        """``[B, D, H, W]`` probability volume of one head."""
        return F.softmax(self.logits[head], dim=1)


@dataclass
class MotionOutput:
    """One motion-network call: the pose initialisation (or given poses) and ``flow_updates`` updates.

    Edges ``(ii[e], jj[e])`` are the pose-graph pairs (keyframe mode: ``0 -> j``). Flow quantities
    are at 1/4 resolution ``(h, w)``, in pixels of that resolution, ``[..., 0]`` = u, ``[..., 1]`` = v.

    Attributes:
        poses: ``1 + flow_updates`` pose sets ``[B, N, 4, 4]`` (world-to-camera, translation in the
            internal unit): the initial set, then the set after each Flow-SE3 update.
        flows: per update, the residual flow R ``[B, E, h, w, 2]``.
        weight_logits: per update, the confidence logits ``[B, E, h, w, 2]`` before the sigmoid.
        weights: per update, ``W = valid * sigmoid(logits)`` ``[B, E, h, w, 2]`` fed to Gauss-Newton.
        coords: per update, the reprojection ``Psi`` of every keyframe pixel by the input poses.
        targets: per update, ``coords + R``, the targets of Gauss-Newton.
        residuals: per update, ``valid * (Psi(updated poses) - target)`` ``[B, E, h, w, 2]`` (empty in
            ``predict``, which reads none).
        valid: per update, ``[B, E, h, w]`` bool: in front of camera j and inside frame j.
        depth: the depth used at 1/4 resolution, ``[B, h, w]`` (keyframe) or ``[B, N, h, w]``
            (global mode), internal unit.
        intrinsics: ``[B, 4]`` at 1/4 resolution.
        ii, jj: ``[E]`` edge endpoints.
        initialised: True when ``poses[0]`` came from the pose-initialisation network.
    """

    poses: list[torch.Tensor]
    flows: list[torch.Tensor] = field(default_factory=list)
    weight_logits: list[torch.Tensor] = field(default_factory=list)
    weights: list[torch.Tensor] = field(default_factory=list)
    coords: list[torch.Tensor] = field(default_factory=list)
    targets: list[torch.Tensor] = field(default_factory=list)
    residuals: list[torch.Tensor] = field(default_factory=list)
    valid: list[torch.Tensor] = field(default_factory=list)
    depth: torch.Tensor | None = None
    intrinsics: torch.Tensor | None = None
    ii: torch.Tensor | None = None
    jj: torch.Tensor | None = None
    initialised: bool = False

    @property
    def final_poses(self) -> torch.Tensor:
        """``[B, N, 4, 4]`` after the last update (internal unit)."""
        return self.poses[-1]


@dataclass
class ModelOutput:
    """Everything a coupled forward pass produced, for the training losses (internal unit).

    Attributes:
        motion: one :class:`MotionOutput` per iteration (empty for ``depth_only``).
        depth: one :class:`DepthOutput` per iteration (empty for ``motion_only``).
        depth_scale: internal unit = metres * depth_scale; divide depths, sigma and pose
            translations by it for metres (:meth:`poses_in_metres`).
    """

    motion: list[MotionOutput]
    depth: list[DepthOutput]
    depth_scale: float

    @property
    def depths(self) -> list[torch.Tensor]:
        """Every intermediate depth ``[B, H, W]`` in order (iteration-major, then hourglass head)."""
        return [d for out in self.depth for d in out.depths]

    @property
    def logits(self) -> list[torch.Tensor]:
        """Every intermediate logit volume ``[B, D, H, W]``, aligned with :attr:`depths`."""
        return [lg for out in self.depth for lg in out.logits]

    @property
    def sigmas(self) -> list[torch.Tensor | None]:
        """Sigma ``[B, H, W]`` of every iteration (internal unit)."""
        return [out.sigma for out in self.depth]

    @property
    def pose_sets(self) -> list[torch.Tensor]:
        """Every intermediate pose set ``[B, N, 4, 4]`` of every motion call, in order."""
        return [p for out in self.motion for p in out.poses]

    @property
    def final_depth(self) -> torch.Tensor:
        return self.depth[-1].depth

    @property
    def final_poses(self) -> torch.Tensor:
        return self.motion[-1].final_poses

    def poses_in_metres(self, poses: torch.Tensor) -> torch.Tensor:
        """Pose translations back to metres."""
        return scale_translation(poses, 1.0 / self.depth_scale)


@dataclass
class Prediction:
    """What :meth:`DeepV2cD.predict` returns, in public units (DESIGN.md section 2).

    Attributes:
        depth: ``[B, H, W]`` keyframe depth in metres.
        sigma: ``[B, H, W]`` learned uncertainty in metres, in ``c [eps, s + eps] / depth_scale``
            with ``c = config.sigma_calibration`` (None when the model has no uncertainty head).
        confidence: ``[B, H, W]`` f in [0, 1] (None without the head).
        entropy: ``[B, H, W]`` entropy (nats) of the depth probability volume, in [0, log D].
        poses: ``[B, N, 4, 4]`` world-to-camera poses in metres, for the frames in the caller's
            order; the keyframe's pose is the identity.
        keyframe: index of the keyframe in the caller's order.
        precision: the precision the networks ran in, ``"fp32"`` or ``"bf16"``.
        five_point: with ``pose_source="five-point"``, per clip one row per neighbour (``frame`` in
            the caller's order, ``used``, ``inliers``, ``inlier_ratio``, ``scale``; see
            :func:`deepv2cd.models.five_point.five_point_poses`); None otherwise.
    """

    depth: torch.Tensor
    sigma: torch.Tensor | None
    confidence: torch.Tensor | None
    entropy: torch.Tensor
    poses: torch.Tensor
    keyframe: int = 0
    precision: str = "fp32"
    five_point: list[list[dict]] | None = None


def scale_translation(poses: torch.Tensor, factor: float) -> torch.Tensor:
    """Poses ``[..., 4, 4]`` with the translation multiplied by ``factor`` (a change of length unit).

    Example:
        >>> T = torch.eye(4); T[0, 3] = 5.0
        >>> scale_translation(T, 0.1)[0, 3]
        tensor(0.5000)
    """
    out = poses.clone()
    out[..., :3, 3] = poses[..., :3, 3] * factor
    return out
