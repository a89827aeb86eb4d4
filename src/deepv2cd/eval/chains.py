"""A keyframe's corners tracked into each neighbour: directly, or on through a neighbour between them.

Lucas-Kanade follows small motions best. Across a wide turn on blurred frames few of the keyframe's
corners survive the direct tracking, where the same corners tracked into a frame between the two
and on from there mostly do. On SynthRoom's walks at 480 x 640 (4 sequences of 12 frames, 5-frame
windows: 96 keyframe-neighbour pairs, 30 of them with a frame between; turns of up to 27 degrees)
the tracked poses went from 0.76 to 0.29 degrees of rotation error and from 11.0 to 8.1 of
translation direction on blurred frames, and from 0.72 / 5.2 to 0.09 / 3.9 on sharp ones.

:class:`KeyframeTracks` tracks the keyframe's corners into each neighbour the way
:func:`~deepv2cd.eval.classical.tracked_pose` does (as the frames are, and smoothed), finds for each
neighbour the frame that splits its motion best (:meth:`KeyframeTracks.bridge`: the clip need not
be in time order, as datasets put the keyframe first) and continues that frame's tracks into the
neighbour (:func:`~deepv2cd.eval.tracking.extend_tracks`). Of the direct and the continued tracks'
poses the one that fits all their tracks the best wins (:func:`~deepv2cd.eval.classical.tracked_poses`).

Example:
    >>> tracks = KeyframeTracks(images, keyframe=2, K=(525.0, 525.0, 319.5, 239.5))  # doctest: +SKIP
    >>> ref = tracks.pose(4); tracks.through(4)          # the pose, and the frame it went through (3)  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._opencv import grey_uint8, need_cv2
from .classical import FivePointPose, track_smoothings, tracked_poses
from .tracking import SMOOTHED_PASS_SIGMA, extend_tracks, track_corners

# A neighbour is tracked through another frame where that path's longer hop (the shift between the
# two frames' pictures, :func:`image_shift`) is under this share of the direct shift: a frame on the
# other side of the keyframe, or one as far away, splits nothing. Tracks continued through a frame
# accumulate the errors of both hops, so a short detour gains nothing.
BRIDGE_SHARE = 0.75
# Frames whose pictures lie closer than this (pixels at their size) are tracked directly.
MIN_BRIDGED_SHIFT_PX = 8.0
# Phase correlation (:func:`image_shift`) runs on the frames shrunk to this width: the hops only order
# the frames, and a shrunk frame holds its dominant shift through blur.
SHIFT_WIDTH = 160

Tracks = tuple[np.ndarray, np.ndarray]


class KeyframeTracks:
    """The keyframe's tracked corners and their poses into each neighbour of one clip, computed on demand.

    Args:
        images: the clip's frames, ``[3, H, W]`` tensors in [0, 255] or uint8 arrays (as
            :func:`~deepv2cd.eval.tracking.track_corners` takes them), all of one size, any order.
        keyframe: index of the keyframe in ``images``.
        K: ``(fx, fy, cx, cy)`` or ``[3, 3]`` for the frames.
        smoothing, threshold_px: as in :func:`~deepv2cd.eval.classical.tracked_pose`.
    """

    def __init__(self, images: Sequence, keyframe: int, K, smoothing: float = SMOOTHED_PASS_SIGMA,
                 threshold_px: float = 1.0):
        if not 0 <= keyframe < len(images):
            raise ValueError(f"keyframe: expected an index in [0, {len(images) - 1}], got {keyframe}")
        self.images, self._grey = images, {}
        self.keyframe, self.K, self.threshold_px = keyframe, K, threshold_px
        self.smoothings = track_smoothings(smoothing)
        self._direct: dict[int, list[Tracks]] = {}
        self._best: dict[int, tuple[FivePointPose, list[Tracks], int | None]] = {}
        self._shift: dict[tuple[int, int], float] = {}

    def grey(self, j: int) -> np.ndarray:
        """Frame ``j`` as ``[H, W]`` uint8."""
        if j not in self._grey:
            self._grey[j] = grey_uint8(self.images[j])
        return self._grey[j]

    def direct(self, j: int) -> list[Tracks]:
        """The keyframe's corners tracked straight into frame ``j``: one ``(points0, points1)`` per pass."""
        if j not in self._direct:
            key = self.grey(self.keyframe)
            self._direct[j] = [track_corners(key, self.grey(j), smoothing=s) for s in self.smoothings]
        return self._direct[j]

    def shift(self, a: int, b: int) -> float:
        """How far frame ``b``'s picture lies from frame ``a``'s, in pixels: the shift that phase
        correlation finds between them (:func:`image_shift`), cached both ways."""
        key = (min(a, b), max(a, b))
        if key not in self._shift:
            self._shift[key] = image_shift(self.grey(a), self.grey(b))
        return self._shift[key]

    def bridge(self, j: int) -> int | None:
        """The frame to track frame ``j`` through: the neighbour whose path's longer hop (keyframe to
        it, it to ``j``: :meth:`shift`) is the shortest, if under :data:`BRIDGE_SHARE` of the direct
        shift and that is at least :data:`MIN_BRIDGED_SHIFT_PX`; else None."""
        direct = self.shift(self.keyframe, j)
        if direct < MIN_BRIDGED_SHIFT_PX:
            return None
        best, best_hop = None, BRIDGE_SHARE * direct
        for m in range(len(self.images)):
            if m in (self.keyframe, j):
                continue
            hop = max(self.shift(self.keyframe, m), self.shift(m, j))
            if hop < best_hop:
                best, best_hop = m, hop
        return best

    def _solve(self, j: int) -> tuple[FivePointPose, list[Tracks], int | None]:
        if j == self.keyframe:
            raise ValueError(f"j: expected a neighbour, got the keyframe ({j})")
        if j not in self._best:
            candidates, through = [self.direct(j)], self.bridge(j)
            if through is not None:  # the bridge's own tracks (direct or continued), on into j
                continued = []
                for (p0, p1), sigma in zip(self._solve(through)[1], self.smoothings):
                    kept, p2 = extend_tracks(self.grey(through), self.grey(j), p1, smoothing=sigma)
                    continued.append((p0[kept], p2[kept]))
                candidates.append(continued)
            poses, win = tracked_poses([t for c in candidates for t in c], self.K, self.threshold_px)
            chosen = win // len(self.smoothings)
            self._best[j] = poses[win], candidates[chosen], (through if chosen else None)
        return self._best[j]

    def pose(self, j: int) -> FivePointPose:
        """Frame ``j``'s tracked pose relative to the keyframe (``matcher`` ``"tracks"``), the better of
        the direct tracks' and, where there is a :meth:`bridge`, the tracks continued through it."""
        return self._solve(j)[0]

    def through(self, j: int) -> int | None:
        """The frame whose tracks :meth:`pose` continued into ``j``; None where the direct tracks won."""
        return self._solve(j)[2]


def image_shift(grey0: np.ndarray, grey1: np.ndarray, width: int = SHIFT_WIDTH) -> float:
    """The length in pixels of the shift that best lines ``grey1`` up with ``grey0`` (phase correlation,
    ``cv2.phaseCorrelate`` under a Hann window, on both shrunk to ``width`` pixels across).

    Args:
        grey0, grey1: ``[H, W]`` uint8 of one size.

    Returns:
        The shift's length in pixels of the frames as given: the image motion of a turn, about 0
        for a step straight ahead.

    Example:
        >>> g = np.uint8(np.random.default_rng(0).uniform(0, 255, (240, 320)))
        >>> round(image_shift(g, np.roll(g, 12, axis=1)))
        12
    """
    cv2 = need_cv2()
    if grey0.shape != grey1.shape:
        raise ValueError(f"images: expected the same size, got {grey0.shape[::-1]} and {grey1.shape[::-1]} (W x H)")
    H, W = grey0.shape
    scale = min(1.0, width / W)
    size = (max(8, round(W * scale)), max(8, round(H * scale)))
    small = [cv2.resize(g, size, interpolation=cv2.INTER_AREA).astype(np.float32) for g in (grey0, grey1)]
    (dx, dy), _ = cv2.phaseCorrelate(small[0], small[1], cv2.createHanningWindow(size, cv2.CV_32F))
    return float(np.hypot(dx * W / size[0], dy * H / size[1]))
