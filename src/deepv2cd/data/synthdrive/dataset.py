"""``SynthDrive``: the procedural driving data set as a map-style ``torch`` Dataset of :class:`Clip`.

Clip ``i`` of a data set with seed ``s`` is a pure function of ``(s, i)``: the scene is drawn from
``numpy.random.default_rng([s, i, 0])``, the sensor noise from ``[s, i, 1]`` and the lidar's random
drops of temporal frame ``t`` from ``[s, i, 2, t]``. Nothing depends on the image size except the
rendering itself, so the same clip can be rendered at 64 x 192 or 192 x 1088.

The standing splits use disjoint seeds, so no clip is in two of them.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from ..clip import Clip
from .render import RenderedClip, render_clip
from .scene import Scene
from .scene_sampling import DEFAULT_SPEED, sample_scene

TRAIN_SEED = 1
TRAIN_CLIPS = 20000
VAL_SEED = 2
VAL_CLIPS = 16
TEST_SEED = 3
TEST_CLIPS = 64
SPLITS = {"train": (TRAIN_SEED, TRAIN_CLIPS), "val": (VAL_SEED, VAL_CLIPS), "test": (TEST_SEED, TEST_CLIPS)}
DEFAULT_SIZE = (192, 1088)
GT_KINDS = ("dense", "lidar")


def _check_size(size) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ValueError(f"size: expected (height, width), got {size!r}") from None
    if h < 8 or w < 8:
        raise ValueError(f"size: expected (height, width) of at least 8 x 8 pixels, got {size!r}")
    return h, w


def _check_speed(speed) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in speed)
    except (TypeError, ValueError):
        raise ValueError(f"speed: expected (slowest, fastest) in metres per frame, got {speed!r}") from None
    if not 0.0 <= lo <= hi <= 5.0:
        raise ValueError(f"speed: expected 0 <= slowest <= fastest <= 5 metres per frame, got {speed!r}")
    return lo, hi


def split_seed(name: str, splits: dict[str, tuple[int, int]]) -> tuple[int, int]:
    """``(seed, clips)`` of a procedural data set's standing split ``name``."""
    if name not in splits:
        raise ValueError(f"split: expected one of {', '.join(splits)}, got {name!r}")
    return splits[name]


class SeededClips(Dataset):
    """What the procedural data sets share: ``num_clips`` clips, clip ``i`` a pure function of ``(seed, i)``."""

    def _set_common(self, num_clips: int, frames: int, size, seed: int, gt: str, gt_kinds: tuple[str, ...]) -> None:
        if int(num_clips) < 0:
            raise ValueError(f"num_clips: expected a number >= 0, got {num_clips}")
        if int(frames) < 2:
            raise ValueError(f"frames: expected at least 2 frames per clip, got {frames}")
        if gt not in gt_kinds:
            raise ValueError(f"gt: expected one of {', '.join(gt_kinds)}, got {gt!r}")
        if int(seed) < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {seed}")
        self.num_clips = int(num_clips)
        self.frames = int(frames)
        self.size = _check_size(size)
        self.seed = int(seed)
        self.gt = gt

    def __len__(self) -> int:
        return self.num_clips

    def _index(self, index: int) -> int:
        i = int(index)
        if i < 0:
            i += self.num_clips
        if not 0 <= i < self.num_clips:
            raise IndexError(f"index {index} out of range for {type(self).__name__} with {self.num_clips} clips")
        return i


class SynthDrive(SeededClips):
    """Procedural dynamic driving clips with dense depth, moving-object masks and a simulated lidar.

    Args:
        num_clips: number of clips (rendered on demand, never stored).
        frames: clip length N >= 2; the keyframe is temporal frame ``(N - 1) // 2`` and comes first.
        size: ``(H, W)`` of the rendered images.
        seed: data-set seed; clip ``i`` depends on ``(seed, i)`` only.
        gt: ``"dense"`` (``depth`` is the dense map, Virtual KITTI-like) or ``"lidar"`` (``depth`` is
            the simulated 64-beam scan, KITTI-like; ``depth_dense`` keeps the dense map).
        speed: ``(slowest, fastest)`` speed of the camera car in metres per frame, drawn uniformly
            per clip (default ``(0.5, 1.5)``, that of the standing splits). A range that reaches 0
            shows a training run slow and standing cameras as well.

    Each item is a :class:`~deepv2cd.data.Clip`: ``images [N, 3, H, W]`` in [0, 255], ``poses
    [N, 4, 4]`` world-to-camera in metres, ``intrinsics [4]``, ``depth``/``depth_dense [H, W]`` in
    metres (0 = sky), ``dynamic [H, W]`` (moving cars) and ``meta`` with ``dataset``, ``seed``,
    ``index``, ``gt``, ``sequence``, ``frame_ids`` (temporal indices in clip order) and ``keyframe``.

    Example:
        >>> ds = SynthDrive(4, frames=3, size=(32, 96))
        >>> clip = ds[0]
        >>> clip.images.shape, clip.meta["frame_ids"]
        (torch.Size([3, 3, 32, 96]), [1, 0, 2])
    """

    def __init__(self, num_clips: int, frames: int = 5, size: tuple[int, int] = DEFAULT_SIZE, seed: int = 0,
                 gt: str = "dense", speed: tuple[float, float] = DEFAULT_SPEED):
        self._set_common(num_clips, frames, size, seed, gt, GT_KINDS)
        self.speed = _check_speed(speed)

    @classmethod
    def split(cls, name: str, frames: int = 5, size: tuple[int, int] = DEFAULT_SIZE, gt: str = "dense",
              speed: tuple[float, float] = DEFAULT_SPEED) -> SynthDrive:
        """The standing ``"train"`` / ``"val"`` / ``"test"`` split (seeds and sizes: module constants).

        The test split (``TEST_SEED``, ``TEST_CLIPS``) is the project's benchmark; render it at the
        model's input size. ``speed`` (metres per frame) widens or narrows the camera's speed range
        for training; the default keeps the standing clips.
        """
        seed, count = split_seed(name, SPLITS)
        return cls(count, frames=frames, size=size, seed=seed, gt=gt, speed=speed)

    def scene(self, index: int) -> Scene:
        """The scene of clip ``index`` (geometry, cars, camera path, light)."""
        return sample_scene(np.random.default_rng([self.seed, self._index(index), 0]), self.frames, self.speed)

    def render(self, index: int, lidar_frames: tuple[int, ...] | None = None) -> RenderedClip:
        """Every frame of clip ``index`` in temporal order with per-frame ground truth.

        Args:
            lidar_frames: temporal indices to scan with the lidar (default: the keyframe only).
        """
        i = self._index(index)
        scene = self.scene(i)
        return render_clip(scene, self.size, np.random.default_rng([self.seed, i, 1]), lidar_frames=lidar_frames,
                           lidar_seed=(self.seed, i, 2))

    def __getitem__(self, index: int) -> Clip:
        i = self._index(index)
        r = self.render(i)
        return rendered_to_clip(r, gt=self.gt, meta={"dataset": "synthdrive", "seed": self.seed, "index": i,
                                                     "sequence": self._sequence(i)})

    def _sequence(self, i: int) -> str:
        # another speed range draws another scene for the same (seed, index): it is another sequence
        # (and another prediction-cache key); the standing splits keep their names
        speed = "" if self.speed == DEFAULT_SPEED else f"-speed{self.speed[0]:g}-{self.speed[1]:g}"
        return f"synthdrive-{self.seed}-{i:06d}{speed}"

    def __repr__(self) -> str:
        return (f"SynthDrive(num_clips={self.num_clips}, frames={self.frames}, size={self.size}, "
                f"seed={self.seed}, gt={self.gt!r}, speed={self.speed})")


def rendered_to_clip(r: RenderedClip, gt: str = "dense", meta: dict | None = None) -> Clip:
    """A :class:`Clip` (keyframe first) from a rendered clip."""
    return clip_from_render(r, gt, r.lidar if gt == "lidar" else None, meta)


def clip_from_render(r, gt: str, sparse: dict | None, meta: dict | None) -> Clip:
    """A :class:`Clip` (keyframe first) from a rendered SynthDrive or SynthRoom clip.

    Args:
        r: a rendered clip (``images``, ``depth``, ``dynamic``, ``poses``, ``intrinsics``, ``key``, ``order()``).
        gt: the kind of ground truth, recorded in ``meta["gt"]``.
        sparse: temporal frame -> the sensor's depth (lidar, RGB-D) that ``depth`` holds, or None
            for the dense depth.
    """
    order = r.order()
    dense = torch.from_numpy(r.depth[r.key].copy())
    if sparse is not None:
        if r.key not in sparse:
            raise ValueError(f"gt={gt!r}: the rendered clip has no {gt} depth of its keyframe")
        depth = torch.from_numpy(sparse[r.key].copy())
    else:
        depth = dense.clone()
    images = torch.from_numpy(np.ascontiguousarray(r.images[order].transpose(0, 3, 1, 2)))
    info = dict(meta or {})
    info.update({"gt": gt, "frame_ids": order, "keyframe": r.key})
    return Clip(images=images, intrinsics=torch.from_numpy(r.intrinsics.astype(np.float32)),
                poses=torch.from_numpy(r.poses[order].astype(np.float32)), depth=depth, depth_dense=dense,
                dynamic=torch.from_numpy(r.dynamic[r.key].copy()), meta=info)
