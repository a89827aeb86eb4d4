"""``Clip``: one training or evaluation sample (N frames, keyframe first) and its batching."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import torch

from .._checks import check_intrinsics, check_shape


@dataclass
class Clip:
    """N frames of a calibrated monocular camera with the keyframe at index 0, and ground truth.

    A single clip has the shapes below; a batch made by :func:`collate` has an extra leading
    dimension ``B`` on every tensor and a list of ``meta`` dicts.

    Attributes:
        images: ``[N, 3, H, W]`` float32 in [0, 255], keyframe first.
        intrinsics: ``[4]`` = ``[fx, fy, cx, cy]`` in pixels of ``images``.
        poses: ``[N, 4, 4]`` world-to-camera poses (metres).
        depth: ``[H, W]`` keyframe depth supervision in metres, 0 = no ground truth.
        depth_dense: ``[H, W]`` dense keyframe depth (metres) when the data set has it, else None.
        dynamic: ``[H, W]`` bool, pixels of moving objects, when known, else None.
        meta: data set, sequence, frame ids, gt kind, ...
    """

    images: torch.Tensor
    intrinsics: torch.Tensor
    poses: torch.Tensor
    depth: torch.Tensor
    depth_dense: torch.Tensor | None = None
    dynamic: torch.Tensor | None = None
    meta: Any = field(default_factory=dict)

    def __post_init__(self) -> None:
        batched = self.images.dim() == 5
        lead = ["B"] if batched else []
        check_shape("images", self.images, [*lead, "N", 3, "H", "W"])
        n, h, w = self.images.shape[-4], self.images.shape[-2], self.images.shape[-1]
        check_intrinsics("intrinsics", self.intrinsics)
        check_shape("intrinsics", self.intrinsics, [*lead, 4])
        check_shape("poses", self.poses, [*lead, n, 4, 4])
        check_shape("depth", self.depth, [*lead, h, w])
        if self.depth_dense is not None:
            check_shape("depth_dense", self.depth_dense, [*lead, h, w])
        if self.dynamic is not None:
            check_shape("dynamic", self.dynamic, [*lead, h, w])

    @property
    def valid(self) -> torch.Tensor:
        """``[.., H, W]`` bool: pixels with depth supervision."""
        return self.depth > 0

    @property
    def num_frames(self) -> int:
        return self.images.shape[-4]

    @property
    def size(self) -> tuple[int, int]:
        """``(H, W)``."""
        return self.images.shape[-2], self.images.shape[-1]

    def to(self, device, non_blocking: bool = False) -> Clip:
        """A copy with every tensor moved to ``device``."""
        moved = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, torch.Tensor):
                value = value.to(device, non_blocking=non_blocking)
            moved[f.name] = value
        return replace(self, **moved)


def collate(clips: list[Clip]) -> Clip:
    """Stack clips into a batched ``Clip`` (for ``DataLoader(collate_fn=collate)``).

    Optional fields (``depth_dense``, ``dynamic``) are stacked when every clip has them and are
    ``None`` otherwise; ``meta`` becomes a list.
    """
    if not clips:
        raise ValueError("collate: got an empty list of clips")
    sizes = {(c.num_frames, *c.size) for c in clips}
    if len(sizes) > 1:
        raise ValueError(f"collate: clips differ in (frames, height, width): {sorted(sizes)}")

    def stack(name):
        values = [getattr(c, name) for c in clips]
        return None if any(v is None for v in values) else torch.stack(values)

    return Clip(
        images=stack("images"),
        intrinsics=stack("intrinsics"),
        poses=stack("poses"),
        depth=stack("depth"),
        depth_dense=stack("depth_dense"),
        dynamic=stack("dynamic"),
        meta=[c.meta for c in clips],
    )
