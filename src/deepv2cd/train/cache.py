"""On-disk prediction cache: the depth predicted for each training clip in the previous epoch.

Stage 2 feeds the motion network either the ground-truth depth or, with a probability that grows
over training, the depth the model itself predicted for that clip the last time it saw it
(DeepV2D's schedule). Entries are float16 ``.npy`` files, one per clip and write, named by the clip
key and the step that wrote them; the index (key -> file) is part of every training checkpoint, so
a resumed run sees exactly the entries an uninterrupted run would have seen at that step.

Entries are stored in the clip's **original geometry**: augmentation may mirror a clip
(``meta["flipped"]``), so a prediction made on the mirrored view is un-flipped before it is written
(:func:`to_original_geometry`) and flipped again when it is fed to a mirrored view
(:func:`to_clip_geometry`). Motion augmentation (still frames, rotated neighbours) never changes the
keyframe, so the keyframe depth needs no other change. Either way the depth the motion network gets
lines up with the images it sees.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import torch

from ..utils.atomic import atomic_path


def clip_key(meta: dict) -> str:
    """A stable file-name-safe key for a clip from its ``meta`` (data set, sequence, frames, index)."""
    parts = [str(meta.get(k)) for k in ("dataset", "sequence", "frame_ids", "index", "seed", "split") if k in meta]
    if not parts:
        raise ValueError("clip meta has none of dataset/sequence/frame_ids/index: cannot key the prediction cache")
    raw = "|".join(parts)
    return hashlib.sha1(raw.encode()).hexdigest()[:20]


def _is_flipped(meta: dict) -> bool:
    return bool(meta.get("flipped", False)) if isinstance(meta, dict) else False


def to_original_geometry(depth: torch.Tensor, meta: dict) -> torch.Tensor:
    """A keyframe depth ``[H, W]`` predicted on the (possibly mirrored) clip, in the clip's original view."""
    return depth.flip(-1) if _is_flipped(meta) else depth


def to_clip_geometry(depth: torch.Tensor, meta: dict) -> torch.Tensor:
    """A cached depth ``[H, W]`` (original view) in the geometry of the augmented clip ``meta`` describes.

    Example:
        >>> d = torch.arange(6.0).view(2, 3)
        >>> to_clip_geometry(d, {"flipped": True})
        tensor([[2., 1., 0.],
                [5., 4., 3.]])
        >>> torch.equal(to_clip_geometry(to_original_geometry(d, {"flipped": True}), {"flipped": True}), d)
        True
    """
    return depth.flip(-1) if _is_flipped(meta) else depth


class PredictionCache:
    """Depth predictions by clip key, stored under ``root``.

    Args:
        root: folder of the cache files.
        index: key -> file name, as saved in a checkpoint (None = empty cache).
    """

    def __init__(self, root: str | os.PathLike, index: dict[str, str] | None = None):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.index: dict[str, str] = dict(index or {})

    def __len__(self) -> int:
        return len(self.index)

    def __contains__(self, key: str) -> bool:
        return key in self.index

    def get(self, key: str) -> torch.Tensor | None:
        """The cached depth ``[H, W]`` (float32, metres, the clip's original geometry) or None."""
        name = self.index.get(key)
        if name is None:
            return None
        path = self.root / name
        if not path.is_file():
            # a file the index names but the disk lost: treat as a miss, never crash a long run
            del self.index[key]
            return None
        return torch.from_numpy(np.load(path).astype(np.float32))

    def put(self, key: str, depth: torch.Tensor, step: int) -> None:
        """Store ``depth [H, W]`` (metres, the clip's original geometry) for ``key`` as written at ``step``.

        The previous file of ``key`` stays on disk until :meth:`prune`: the last checkpoint's index
        may still name it.
        """
        name = f"{key}.{step:08d}.npy"
        with atomic_path(self.root / name) as tmp:
            with open(tmp, "wb") as f:
                np.save(f, depth.detach().float().cpu().numpy().astype(np.float16))
        self.index[key] = name

    def prune(self) -> int:
        """Delete files the index does not name: call after saving a checkpoint (its index is now
        the reference) and on resume (files written after the checkpoint are not part of the run)."""
        keep = set(self.index.values())
        removed = 0
        for path in self.root.glob("*.npy"):
            if path.name not in keep:
                path.unlink(missing_ok=True)
                removed += 1
        return removed


def store_predictions(cache: PredictionCache, metas: list[dict], depths: torch.Tensor, step: int) -> None:
    """Store a batch's predicted keyframe depths ``[B, H, W]`` (metres, the augmented clips' geometry)
    under each clip's key, in the clip's original geometry."""
    for b, meta in enumerate(metas):
        cache.put(clip_key(meta), to_original_geometry(depths[b], meta), step)
