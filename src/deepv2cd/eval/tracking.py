"""Corners of one frame tracked into the next, for the classical poses of consecutive video frames.

Shi-Tomasi corners tracked by pyramidal Lucas-Kanade, forward and back (:func:`track_corners`),
where their grey levels vary every way (:func:`isotropy`), through a change of exposure where the
frames have one (:func:`exposure_changed`, :func:`local_contrast`).
:func:`deepv2cd.eval.classical.tracked_pose` fits a five-point pose to the tracks.
"""

from __future__ import annotations

import numpy as np

from ._opencv import grey_uint8, need_cv2

# Corner tracking (:func:`track_corners`): the most corners tracked, and how near its corner a track
# tracked back must end: one that comes back elsewhere has slid along an edge or into an occlusion.
TRACKED_CORNERS = 3000
FORWARD_BACKWARD_PX = 0.5
# A corner whose grey levels over the tracking window (LK_WINDOW) vary along one direction only (the
# structure tensor's eigenvalues, smaller over larger, under MIN_ISOTROPY: a plank's grain, the edge
# of a shelf) pins its motion across that direction alone, and Lucas-Kanade slides it along: coherent
# errors, the same on every plank, that a wrong pose fits better than the true one. On SynthRoom's
# frames at 480 x 640 such tracks ended 0.7-1.6 px from their true position (median) where the
# others ended 0.13-0.2 px from it, and on a walk over a plank floor they were 42 % of the tracks.
LK_WINDOW = 21
MIN_ISOTROPY = 0.1
# :func:`deepv2cd.eval.classical.tracked_pose` tracks the frames as they are and smoothed by a
# Gaussian of this many pixels: motion blur that differs from one frame to the next (a hand-held
# camera's) biases Lucas-Kanade, and smoothing both frames evens it out, at some loss of precision
# on sharp frames.
SMOOTHED_PASS_SIGMA = 2.0
# A change of the grey levels around the tracks beyond this (the median difference, in grey levels;
# the median ratio, off 1) is a change of exposure (:func:`exposure_changed`); with fewer tracks than
# MIN_EXPOSURE_TRACKS it cannot be told, and the local contrasts are tracked too.
EXPOSURE_TOLERANCE = (4.0, 0.04)
MIN_EXPOSURE_TRACKS = 50
# The neighbourhood (Gaussian, pixels) of :func:`local_contrast`, and the floor of its spread (a
# share of the frame's mean spread: about 4 grey levels on SynthRoom's frames).
LOCAL_CONTRAST_SIGMA = 7.0
LOCAL_CONTRAST_FLOOR = 0.2


def track_corners(image0, image1, corners: int = TRACKED_CORNERS,
                  forward_backward_px: float = FORWARD_BACKWARD_PX,
                  min_isotropy: float = MIN_ISOTROPY, smoothing: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Corners of ``image0`` tracked into ``image1`` by pyramidal Lucas-Kanade, both ways.

    Shi-Tomasi corners (``cv2.goodFeaturesToTrack``) are tracked forward and the result tracked
    back (``cv2.calcOpticalFlowPyrLK``, 5 pyramid levels: motions up to about 150 pixels); a track
    is kept where it comes back within ``forward_backward_px`` of its corner and ends inside the
    image. Corners that vary along one direction only (:func:`isotropy` under ``min_isotropy``; 0
    keeps all) are not tracked: they slide along their edge. Tracking needs no descriptor, so it
    holds on the blurred and weakly textured frames of hand-held video where SIFT finds too few
    matches (the ScanNet demo clip: 210-350 tracked inliers against 17-34 SIFT inliers), but not
    across wide baselines or large changes of scale.

    Args:
        image0, image1: ``[3, H, W]`` tensors in [0, 255] or ``[H, W, 3]`` / ``[H, W]`` uint8, same size.
        corners: the most corners taken in ``image0``.
        forward_backward_px: how near its corner a track tracked back must end.
        min_isotropy: the least :func:`isotropy` over the tracking window of a corner tracked.
        smoothing: the standard deviation in pixels of a Gaussian both frames are smoothed by
            first (0: none; :data:`SMOOTHED_PASS_SIGMA` evens out motion blur).

    Returns:
        ``(points0 [M, 2], points1 [M, 2])`` float64 pixel coordinates (x, y).
    """
    cv2 = need_cv2()
    g0, g1 = grey_uint8(image0), grey_uint8(image1)
    if g0.shape != g1.shape:
        raise ValueError(f"images: expected the same size, got {g0.shape[::-1]} and {g1.shape[::-1]} (W x H)")
    if smoothing > 0:
        g0, g1 = (cv2.GaussianBlur(g, (0, 0), smoothing) for g in (g0, g1))
    start = cv2.goodFeaturesToTrack(g0, corners, 0.001, 5, blockSize=7)
    start = np.zeros((0, 2), np.float32) if start is None else start.reshape(-1, 2).astype(np.float32)
    if min_isotropy > 0 and len(start):
        start = start[isotropy(g0, start) >= min_isotropy]
    if not len(start):  # no structure, or none that varies every way
        none = np.zeros((0, 2))
        return none, none
    p0, p1 = _lucas_kanade_both_ways(g0, g1, start, forward_backward_px)
    # Lucas-Kanade assumes the grey levels stay: a new exposure biases the tracks (a gain of 1.25 by
    # 0.34 px) or loses them (a gain of 0.7: all of a SynthRoom pair's). Where the grey levels around
    # the tracks changed, or too few tracks are left to tell, the corners are tracked again between
    # the frames' local contrasts, which an exposure leaves as they are, and the pass that keeps
    # more tracks wins. Frames of one exposure keep the plain tracks, the finer on blurred frames.
    if len(p0) < MIN_EXPOSURE_TRACKS or exposure_changed(g0, g1, p0, p1):
        q0, q1 = _lucas_kanade_both_ways(local_contrast(g0), local_contrast(g1), start, forward_backward_px)
        if len(q0) > len(p0):
            p0, p1 = q0, q1
    return p0, p1


def exposure_changed(grey0: np.ndarray, grey1: np.ndarray, points0: np.ndarray, points1: np.ndarray,
                     radius: int = 3) -> bool:
    """Whether the mean grey level around matched points changed between two frames by more than
    :data:`EXPOSURE_TOLERANCE` (median difference in grey levels, median ratio off 1): a change of
    exposure. Blur leaves the means (not the contrast), so motion blur alone does not count.

    Args:
        grey0, grey1: ``[H, W]`` uint8; points0, points1: ``[M, 2]`` matched pixels (x, y);
        radius: of the square neighbourhood averaged.
    """
    cv2 = need_cv2()
    means = []
    for grey, points in ((grey0, points0), (grey1, points1)):
        mean = cv2.blur(grey.astype(np.float32), (2 * radius + 1, 2 * radius + 1))
        H, W = grey.shape
        x = np.clip(np.rint(points[:, 0]).astype(int), 0, W - 1)
        means.append(mean[np.clip(np.rint(points[:, 1]).astype(int), 0, H - 1), x].astype(np.float64))
    m0, m1 = means
    lit = m0 > 8.0  # dark pixels say little of a gain
    shift = float(np.median(m1 - m0))
    ratio = float(np.median(m1[lit] / m0[lit])) if lit.any() else 1.0
    return abs(shift) > EXPOSURE_TOLERANCE[0] or abs(ratio - 1.0) > EXPOSURE_TOLERANCE[1]


def local_contrast(grey: np.ndarray, sigma: float = LOCAL_CONTRAST_SIGMA,
                   floor: float = LOCAL_CONTRAST_FLOOR) -> np.ndarray:
    """Each pixel less its neighbourhood's mean, over the neighbourhood's standard deviation (plus
    ``floor`` times the frame's mean of it, so that flat regions stay flat), as uint8 around 128: a
    gain and an offset of the grey levels leave it as it is.

    Args:
        grey: ``[H, W]`` uint8; sigma: the Gaussian neighbourhood's standard deviation in pixels.

    Returns:
        ``[H, W]`` uint8.

    Example:
        >>> g = np.uint8(np.random.default_rng(0).uniform(40, 160, (64, 64)))
        >>> brighter = np.uint8(1.5 * g.astype(float) + 10)
        >>> int(np.abs(local_contrast(brighter).astype(int) - local_contrast(g)).max()) <= 4
        True
    """
    cv2 = need_cv2()
    x = grey.astype(np.float32)
    mean = cv2.GaussianBlur(x, (0, 0), sigma)
    spread = np.sqrt(np.maximum(cv2.GaussianBlur(x * x, (0, 0), sigma) - mean * mean, 0.0))
    scale = 48.0 / (spread + floor * float(spread.mean()) + 1e-6)
    return np.clip(128.0 + (x - mean) * scale, 0, 255).round().astype(np.uint8)


def isotropy(grey: np.ndarray, points: np.ndarray, window: int = LK_WINDOW) -> np.ndarray:
    """How evenly the grey levels around each point vary in every direction: the smaller eigenvalue of
    the structure tensor summed over a ``window`` x ``window`` box, over the larger (``[M]`` in [0, 1]:
    0 along a straight edge, 1 on a blob or a corner of two equal edges).

    Args:
        grey: ``[H, W]`` uint8 or float32; points: ``[M, 2]`` pixel coordinates (x, y), rounded
            to the pixel (clipped to the image).
        window: the side of the box, odd (Lucas-Kanade's window: :data:`LK_WINDOW`).

    Example:
        >>> g = np.zeros((64, 64), np.uint8); g[:, 32:] = 200          # a vertical edge
        >>> float(isotropy(g, np.array([[32.0, 32.0]]))[0]) < 0.01
        True
    """
    cv2 = need_cv2()
    if grey.ndim != 2:
        raise ValueError(f"grey: expected [H, W], got shape {list(grey.shape)}")
    H, W = grey.shape
    ix = np.clip(np.rint(np.asarray(points, np.float64)).astype(int), 0, [W - 1, H - 1])
    eig = cv2.cornerEigenValsAndVecs(grey, window, 3)[ix[:, 1], ix[:, 0], :2]
    small, large = eig.min(axis=1), eig.max(axis=1)
    return np.where(large > 0, small / np.maximum(large, 1e-30), 0.0)


def extend_tracks(grey0: np.ndarray, grey1: np.ndarray, points: np.ndarray,
                  forward_backward_px: float = FORWARD_BACKWARD_PX,
                  smoothing: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Points of ``grey0`` (the ends of earlier tracks) tracked on into ``grey1``, both ways, as
    :func:`track_corners` tracks its corners (without its change-of-exposure pass).

    Args:
        grey0, grey1: ``[H, W]`` uint8 of the same size; points: ``[M, 2]`` pixels of ``grey0`` (x, y);
        forward_backward_px, smoothing: as in :func:`track_corners`.

    Returns:
        ``(kept [M] bool, points1 [M, 2])``: which points were tracked (their rows of ``points1``
        hold where they went; the others are undefined).
    """
    cv2 = need_cv2()
    if grey0.shape != grey1.shape:
        raise ValueError(f"images: expected the same size, got {grey0.shape[::-1]} and {grey1.shape[::-1]} (W x H)")
    if not len(points):
        return np.zeros(0, bool), np.zeros((0, 2))
    if smoothing > 0:
        grey0, grey1 = (cv2.GaussianBlur(g, (0, 0), smoothing) for g in (grey0, grey1))
    return _lucas_kanade_mask(grey0, grey1, np.asarray(points, np.float32).reshape(-1, 2), forward_backward_px)


def _lucas_kanade_mask(g0: np.ndarray, g1: np.ndarray, start: np.ndarray,
                       forward_backward_px: float) -> tuple[np.ndarray, np.ndarray]:
    cv2 = need_cv2()
    lk = {"winSize": (LK_WINDOW, LK_WINDOW), "maxLevel": 4,
          "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)}
    ahead, found, _ = cv2.calcOpticalFlowPyrLK(g0, g1, start, None, **lk)
    back, found_back, _ = cv2.calcOpticalFlowPyrLK(g1, g0, ahead, None, **lk)
    p1 = ahead.reshape(-1, 2).astype(np.float64)
    H, W = g0.shape
    keep = ((found.ravel() == 1) & (found_back.ravel() == 1)
            & (np.linalg.norm(back.reshape(-1, 2) - start, axis=1) < forward_backward_px)
            & (p1[:, 0] >= 0) & (p1[:, 0] <= W - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= H - 1))
    return keep, p1


def _lucas_kanade_both_ways(g0: np.ndarray, g1: np.ndarray, start: np.ndarray,
                            forward_backward_px: float) -> tuple[np.ndarray, np.ndarray]:
    keep, p1 = _lucas_kanade_mask(g0, g1, start, forward_backward_px)
    return start.astype(np.float64)[keep], p1[keep]
