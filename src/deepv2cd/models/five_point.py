"""Five-point poses for ``predict``: the classical two-view geometry, in metres through the network's depth.

The motion network tracks the motions it was trained on (consecutive video frames) and walks off
on wider ones: two photos of a room or a stereo pair. SIFT matches and Nister's five-point solver
(:func:`deepv2cd.eval.classical.five_point_pose`) recover such a pose from the frames at their own
size, but only up to scale. This module gives it the network's scale: the inlier matches are
triangulated with the unit-length translation, and the ratio of the network's keyframe depth to
the triangulated depth at those pixels (its median) is the translation's length in metres. Where
the SIFT matches are too few (blurred or weakly textured frames), corners tracked from the keyframe
into the neighbour stand in for them, directly or on through a frame between the two
(:class:`deepv2cd.eval.chains.KeyframeTracks`).

Each neighbour keeps the motion network's pose where the five-point pose is not reliable
(:attr:`FivePointPose.reliable`: too few inliers, or too small a share of the matches, by either
matcher) or its inliers hardly move (:data:`MIN_FLOW_PX`, :data:`MAX_FLOW_GAIN`): textureless
frames and a camera that stands still fall back to the network. Where the inliers move but hardly
without the rotation (a camera turning on the spot, :data:`MIN_TRANSLATION_FLOW_PX`), the
neighbour takes the rotation with the network's translation: the five-point one, or the pure
rotation fitted to the inliers (:func:`deepv2cd.eval.rotation.rotation_between`) where that fits
them the better. After
the photometric refinement, a refined pose that no longer fits the five-point inliers gets the
five-point pose back, and a turn on the spot keeps the matches' rotation (:func:`keep_consistent`).

Needs OpenCV (``opencv-python-headless``, a dependency of the package).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .._checks import check_shape
from ..eval.chains import KeyframeTracks
from ..eval.classical import _camera_matrix, five_point_pose, sampson_error, sift_features
from ..eval.rotation import rotation_between
from .scale_from_depth import (  # noqa: F401 (re-exported: predict's five-point poses are read with them)
    MIN_PARALLAX_DEG,
    MIN_SCALE_POINTS,
    depth_agreement,
    depth_at,
    metric_scale,
    reprojection_error,
    translation_flow,
    triangulate_keyframe_depth,
)

# A refined pose is kept while the five-point inliers' median Sampson error under it stays within
# this factor of the five-point pose's own (or within REFINED_FLOOR_PX): beyond, the alignment has
# left the geometry the matches fix. It does so wherever the network's depth is poor: on wide
# baselines (real stereo pairs: the error grows 2.5-70 times, and Middlebury's Motorcycle ended
# 0.55 / 2.9 degrees off where the five-point pose is 0.04 / 0.49) and on real video (the real
# traffic drive, 66 pairs matched at 375 x 1125: 1.0-7 times, refined 0.08 / 14.1 against the
# five-point 0.04 / 1.8 from the lidar's). On rendered consecutive frames the refined poses stay
# within 0.7-1.7 times and are the better (40 SynthDrive pairs at 192 x 576: 0.026 / 0.23 against
# 0.045 / 0.59); this factor keeps those.
REFINED_FACTOR = 1.25
REFINED_FLOOR_PX = 0.05
# A rotation-only neighbour (below MIN_TRANSLATION_FLOW_PX) has no epipolar geometry to hold it
# to: its refined pose is held to its inliers through the network's depth instead (their median
# reprojection error, :func:`reprojection_error`), within REFINED_FACTOR times the five-point
# pose's plus this many pixels, the translation flow that makes a row rotation-only. On 13 such
# SynthRoom pairs of a camera held still (1-4 mm steps) the refinement took 4 from 0.04 to
# 0.36-0.49 degrees of rotation error and 3-4 cm of translation, which reprojects the inliers
# 2.9-3.7 px off; the other refinements reproject them 0.35-0.95 px off.
ROTATION_ONLY_SLACK_PX = 0.5

# The inliers must move by at least this much (median, pixels of the matched frames): below, the
# frames are as good as the same and the network's poses are kept. Down to here the rotation holds:
# on the real traffic drive, a car creeping 2-40 cm a frame (inliers moving 0.6-3.7 px), the
# five-point rotations lie 0.005-0.09 degrees from the lidar's (mean 0.04; the network's 0.08).
MIN_FLOW_PX = 0.5

# The translation's direction needs the inliers to move by this much once the rotation is taken out
# (median, pixels): below, it is ill-conditioned (a 1 cm step before a rendered room, 0.17 px left
# after the rotation, pointed 90 degrees off), and the pose takes the rotation with the network's
# translation. On the traffic drive, pairs at 0.54-1.0 px point within 1.7-5.3 degrees. So is a pair
# that a pure rotation fitted to the inliers (:func:`~deepv2cd.eval.rotation.rotation_between`)
# leaves closer than this (a turn on the spot), and that fit is its rotation where it reprojects the
# inliers through the network's depth the closer (a camera held still: see that module).
MIN_TRANSLATION_FLOW_PX = 0.5
# ... and within this many times the five-point pose's own median Sampson error: noise alone leaves a
# pure rotation's reprojection error about twice that, a camera held still (SynthRoom, 1-5 mm steps)
# 2.1-4.1 times, and a car creeping 2-3 cm a frame (the real traffic drive) 8-10 times, where the
# five-point direction holds (1.9-4.1 degrees against the chained lidar poses) and the pair is no
# turn on the spot.
TURN_RESIDUAL_FACTOR = 5.0

# Nor may the five-point rotation, taken out, leave the inliers moving much more than they do (by
# MAX_FLOW_GAIN times, plus FLOW_SLACK_PX): a large turn cancelled by a large translation that
# explains a small motion is the degenerate solution of a camera that hardly moves (translation flow
# 7-19 px against 0.5-1.2 px observed, with plain RANSAC on the traffic drive), where true poses
# leave about as much or less.
MAX_FLOW_GAIN = 3.0
FLOW_SLACK_PX = 2.0

# Corners tracked into the neighbour (:func:`tracked_pose`) stand in for unreliable SIFT matches on
# frames of at least this many pixels. On smaller ones their poses are coarser than the refined
# network's: on SynthDrive's test split at 64 x 192 they were taken for 21 % of the neighbours and
# the translation direction went from 0.96 to 1.21 degrees; at 480 x 640 (SynthRoom in the TUM
# layout, 3-frame clips) the rotation went from 0.34 to 0.26 degrees and the direction from 30.6 to 26.8.
MIN_TRACKING_PIXELS = 320 * 240

# A SIFT pose whose triangulated depths no one scale maps onto the network's (:func:`depth_agreement`:
# the median absolute deviation of their log ratio over this) gives way to the tracked corners' pose
# where theirs agree. A wrong translation direction triangulates such depths, and their median ratio
# can be anything: a SynthRoom pair 69 degrees off in direction spread 0.82 and took a length of
# 2.6 m for a 7.8 cm step, which broke the chained trajectory (ATE 0.27 m); the tracked corners' pose
# there is 2.7 degrees off. Correct poses spread 0.02-0.42 on SynthRoom at 480 x 640 and 0.03-0.29 on
# the real traffic drive; where the network's depth is poor, more (a real stereo rig with the indoor
# model: up to 1.3; NYU with the driving model: 0.44-0.69), and the SIFT pose stays unless the
# tracked one agrees.
MAX_DEPTH_SPREAD = 0.6
# ... and where the tracked pose also explains this share of the SIFT inliers within a pixel: the SIFT
# matches are right where only their pose is wrong. Tracks can be wrong where SIFT is not: on a real
# stereo rig's chessboard pair (a wide baseline over a repeated pattern) the tracked pose was 3 degrees
# and 119 degrees of direction off where SIFT's was 0.4 and 0.2, with a spread of 1.0-1.3.
MIN_EXPLAINED = 0.5
# A usable SIFT pose also gives way to a usable tracked one where it fits the tracks much the worse
# (:func:`prefers_tracks`): it moves the tracked inliers off their epipolar lines by more than this
# many times the tracked pose's own median Sampson error, while the tracked pose moves the SIFT
# inliers off theirs by a smaller factor of the SIFT pose's own. On SynthRoom's sharp sequences 16 of the 18
# pairs where both are reliable do so (factors 2-80, against 1.0-1.5 the other way: the SIFT inliers
# include the walkers and blurred keypoints): the poses go from 0.42 / 16.0 degrees to 0.04 / 1.6.
# On the real traffic drive none of 68 does (factors up to 1.75), where the two are about as close to
# the lidar poses (0.81 degrees of direction against the tracks' 0.76).
MAX_MISFIT = 2.0


@dataclass(frozen=True)
class Matches:
    """The inlier matches of one five-point pose, kept to check a refined pose against them.

    Attributes:
        points0, points1: ``[M, 2]`` pixels in the keyframe and the neighbour; K: ``[4]`` for them;
        median_px: their median Sampson error under the five-point pose (:func:`sampson_error`),
            or where ``depth`` is given (a rotation-only pose) their median reprojection error
            through it (:func:`reprojection_error`).
        depth: ``[M]`` the network's keyframe depth at ``points0`` in metres, or None.
    """

    points0: np.ndarray
    points1: np.ndarray
    K: np.ndarray
    median_px: float
    depth: np.ndarray | None = None


def inlier_flow(ref, K) -> tuple[float, float]:
    """Median displacement in pixels of a five-point pose's inliers, as observed and with its
    rotation taken out (each keyframe point moved by the rotation's homography ``K R K^-1`` first)."""
    Km = _camera_matrix(K)
    observed = np.linalg.norm(ref.points1 - ref.points0, axis=1)
    turned = np.c_[ref.points0, np.ones(len(ref.points0))] @ (Km @ ref.pose[:3, :3] @ np.linalg.inv(Km)).T
    moved = np.linalg.norm(ref.points1 - turned[:, :2] / turned[:, 2:], axis=1)
    return float(np.median(observed)), float(np.median(moved))


def _no_longer_than_shown(g: torch.Tensor, points0: np.ndarray, K, depth: np.ndarray, moved: float) -> torch.Tensor:
    # ``g`` with its translation shortened where it moves ``points0`` through ``depth`` by more than
    # the ``moved`` px that the matches move once the rotation is out (:func:`translation_flow`)
    shown = translation_flow(points0, g.numpy(), K, depth) if len(points0) else 0.0
    if shown > moved:
        g = g.clone()
        g[:3, 3] *= moved / shown
    return g


def misfit(pose: np.ndarray, matched, K) -> float:
    """How many times worse ``pose`` fits ``matched``'s inliers than ``matched``'s own pose does: the
    ratio of their median Sampson errors (:func:`sampson_error`)."""
    own = float(np.median(sampson_error(matched.points0, matched.points1, matched.pose, K)))
    return float(np.median(sampson_error(matched.points0, matched.points1, pose, K))) / max(own, 1e-9)


def prefers_tracks(tracked, sift, K) -> bool:
    """Whether a usable tracked pose should replace a usable SIFT one: the SIFT pose fits the tracked
    inliers more than :data:`MAX_MISFIT` times worse than their own pose, and worse than the tracked
    pose fits the SIFT inliers (:func:`misfit` both ways)."""
    sift_on_tracks = misfit(sift.pose, tracked, K)
    return sift_on_tracks > MAX_MISFIT and misfit(tracked.pose, sift, K) < sift_on_tracks


def usable(ref, flow_px: float, translation_flow_px: float) -> bool:
    """Whether a five-point pose may replace the network's: reliable (:attr:`FivePointPose.reliable`),
    its inliers moving by :data:`MIN_FLOW_PX` or more, and its rotation, taken out, not leaving them
    moving by more than :data:`MAX_FLOW_GAIN` times as much plus :data:`FLOW_SLACK_PX` (the degenerate
    solution of a camera that hardly moves). ``flow_px``, ``translation_flow_px``: :func:`inlier_flow`."""
    return (ref.reliable and flow_px >= MIN_FLOW_PX
            and translation_flow_px <= MAX_FLOW_GAIN * flow_px + FLOW_SLACK_PX)


def five_point_poses(images: torch.Tensor, intrinsics: torch.Tensor, depth: torch.Tensor,
                     network_poses: torch.Tensor, keyframe: int = 0) -> tuple[torch.Tensor, list[dict]]:
    """Each neighbour's pose relative to the keyframe from five-point RANSAC, scaled by ``depth``.

    Args:
        images: ``[N, 3, H, W]`` in [0, 255] (larger is better: the frames as given).
        intrinsics: ``[4]`` = ``(fx, fy, cx, cy)`` for ``images``.
        depth: ``[H, W]`` the keyframe's depth in metres at the images' size (the network's).
        network_poses: ``[N, 4, 4]`` world-to-camera poses in metres (the motion network's), kept
            for frames without a reliable five-point pose; their translation length is kept too
            where the matches have too little parallax to give a scale.
        keyframe: index of the keyframe.

    Returns:
        ``(poses [N, 4, 4], rows)``: poses relative to the keyframe (identity there), in
        ``network_poses``' dtype, and one row per neighbour: ``frame``, ``used`` (the five-point
        pose taken), ``translation`` (its translation's direction taken too: the inliers move by
        :data:`MIN_TRANSLATION_FLOW_PX` or more once the rotation is out; else the rotation comes
        with the network's translation, the five-point rotation or a pure rotation's fit
        (:func:`~deepv2cd.eval.rotation.rotation_between`), whichever then reprojects the inliers
        through the network's depth the closer; a length taken from the network is shortened where
        it would move the inliers, through the network's depth, by more than they move once the
        rotation is out: :func:`translation_flow`), ``matcher``
        (``"sift"``, or ``"tracks"`` where the SIFT pose was not :func:`usable`, or its depths
        spread over :data:`MAX_DEPTH_SPREAD` (and the tracked pose agreed), or it misfits the
        tracked inliers (:data:`MAX_MISFIT`), and the tracked corners' pose was usable, on frames of
        :data:`MIN_TRACKING_PIXELS` or more), ``through`` (the frame whose
        tracks were continued into this one, :meth:`~deepv2cd.eval.chains.KeyframeTracks.through`;
        None for direct tracks and SIFT), ``inliers``, ``inlier_ratio``,
        ``flow_px`` and ``translation_flow_px`` (the inliers' median displacement, and without the
        five-point rotation: :func:`inlier_flow`; the pose is not used under :data:`MIN_FLOW_PX` or
        beyond :data:`MAX_FLOW_GAIN`), ``turn_px`` (the inliers' median distance from a pure
        rotation's fit where it is under :data:`MIN_TRANSLATION_FLOW_PX`: a turn on the spot, and
        ``translation`` false; else None), ``depth_spread`` (:func:`depth_agreement`; None where no scale was
        fitted) and ``scale`` (metres per unit of the five-point translation; None where the
        network's length was kept: too little parallax, or no translation taken); rows used also hold
        their inlier ``matches`` (:class:`Matches`, for :func:`keep_consistent`; rotation-only ones
        with the network's depth at them).
    """
    n = images.shape[0]
    if images.dim() != 4 or images.shape[1] != 3:
        raise ValueError(f"images: expected [N, 3, H, W], got shape {list(images.shape)}")
    check_shape("depth", depth, [images.shape[-2], images.shape[-1]])
    check_shape("network_poses", network_poses, [n, 4, 4])
    net = network_poses.detach().cpu().double()
    net = net @ torch.linalg.inv(net[keyframe])
    poses, rows = net.clone(), []
    K = intrinsics.detach().cpu().double().reshape(4)
    d = depth.detach().cpu().double().numpy()
    key = sift_features(images[keyframe])
    tracks = KeyframeTracks(images, keyframe, K.numpy()) if images.shape[-2] * images.shape[-1] >= MIN_TRACKING_PIXELS \
        else None

    def assess(pose):  # usable?, the inliers' flows, a turn on the spot, the metric scale and depth spread
        flow, moved = inlier_flow(pose, K) if pose.inliers else (0.0, 0.0)
        ok, turn = usable(pose, flow, moved), None
        if ok:  # a pure rotation that moves the inliers onto their matches: the camera turned on the spot
            R, errors = rotation_between(pose.points0, pose.points1, K)
            residual = float(np.median(errors))
            own = float(np.median(sampson_error(pose.points0, pose.points1, pose.pose, K)))
            if residual < MIN_TRANSLATION_FLOW_PX and residual < TURN_RESIDUAL_FACTOR * own:
                turn = R, residual
        still = turn is not None or moved < MIN_TRANSLATION_FLOW_PX
        fit = depth_agreement(pose.points0, pose.points1, pose.pose, K, d) if ok and not still else (None, None)
        return ok, flow, moved, turn, *fit

    def explains(pose, matched) -> bool:  # most of the other pose's inliers lie within RANSAC's 1 pixel of it
        return float(np.mean(sampson_error(matched.points0, matched.points1, pose, K) < 1.0)) >= MIN_EXPLAINED

    for j in range(n):
        if j == keyframe:
            continue
        ref = five_point_pose(key, images[j], K)
        ok, flow, moved, turn, scale, spread = assess(ref)
        # blurred frames, a degenerate solution, or depths no one scale maps onto the network's: try tracks
        # ... or a SIFT pose that the tracked corners' pose fits the matches of both the better
        if tracks is not None:
            tracked = tracks.pose(j)
            alternative = assess(tracked)
            tracked_ok, tracked_spread = alternative[0], alternative[-1]
            far = (spread or 0.0) > MAX_DEPTH_SPREAD
            if tracked_ok and (not ok or ((tracked_spread or 0.0) <= MAX_DEPTH_SPREAD and (
                    (far and explains(tracked.pose, ref)) or prefers_tracks(tracked, ref, K)))):
                ref, (ok, flow, moved, turn, scale, spread) = tracked, alternative
        row = {"frame": j, "used": False, "translation": False, "matcher": ref.matcher, "inliers": ref.inliers,
               "inlier_ratio": round(ref.inlier_ratio, 3), "flow_px": round(flow, 2),
               "translation_flow_px": round(moved, 2), "turn_px": None if turn is None else round(turn[1], 2),
               "scale": None,
               "through": tracks.through(j) if ref.matcher == "tracks" else None}
        rows.append(row)
        if not ok:
            continue
        g = torch.from_numpy(ref.pose.copy())
        translation = moved >= MIN_TRANSLATION_FLOW_PX and turn is None
        row["depth_spread"] = None if spread is None else round(spread, 3)
        if translation:
            g[:3, 3] *= float(net[j, :3, 3].norm()) if scale is None else scale
        else:  # the direction is ill-conditioned: the rotation, the network's translation
            g[:3, 3] = net[j, :3, 3]
        if scale is None:  # a length the matches did not fix (rotation-only rows among them)
            z = depth_at(ref.points0, d)
            seen = np.isfinite(z) & (z > 0)
            g = _no_longer_than_shown(g, ref.points0[seen], K, z[seen], moved)
            if not translation and turn is not None and seen.sum() >= MIN_SCALE_POINTS:
                # a turn on the spot instead of the five-point rotation, where it reprojects the inliers the closer
                spun = g.clone()
                spun[:3, :3] = torch.from_numpy(turn[0])
                spun = _no_longer_than_shown(spun, ref.points0[seen], K, z[seen], turn[1])
                p0, p1 = ref.points0[seen], ref.points1[seen]
                if np.median(reprojection_error(p0, p1, spun.numpy(), K, z[seen])) < \
                        np.median(reprojection_error(p0, p1, g.numpy(), K, z[seen])):
                    g = spun
        if not bool(torch.isfinite(g).all()):
            continue
        poses[j], row["used"], row["translation"] = g, True, translation
        row["scale"] = None if scale is None else round(scale, 6)
        # held to the matches after the refinement: by their epipolar geometry, or through the depth
        if translation:
            row["matches"] = Matches(ref.points0, ref.points1, K.numpy(),
                                     float(np.median(sampson_error(ref.points0, ref.points1, ref.pose, K))))
        elif seen.sum() >= MIN_SCALE_POINTS:
            p0, p1 = ref.points0[seen], ref.points1[seen]
            row["matches"] = Matches(p0, p1, K.numpy(), float(np.median(reprojection_error(p0, p1, g.numpy(), K,
                                                                                              z[seen]))), z[seen])
    return poses.to(network_poses.dtype), rows


def five_point_clip(frames: torch.Tensor, intrinsics: torch.Tensor, depth: torch.Tensor, poses: torch.Tensor,
                    depth_scale: float = 1.0) -> tuple[torch.Tensor, list[list[dict]]]:
    """:func:`five_point_poses` for a batch of clips, keyframe first, in a length unit of the caller's.

    Args:
        frames: ``[B, N, 3, H, W]`` the frames matched (any size); intrinsics: ``[B, 4]`` for them.
        depth: ``[B, h, w]`` keyframe depth (resized to the frames' size here); poses: ``[B, N, 4, 4]``
            the network's, in the same unit: ``depth_scale`` times metres (the networks' unit).

    Returns:
        ``(poses [B, N, 4, 4], rows per clip)``, the poses in ``poses``' unit and dtype.
    """
    try:
        import cv2  # noqa: F401
    except ImportError:
        raise ImportError("pose_source='five-point' needs OpenCV (pip install opencv-python-headless); "
                          "pose_source='network' runs without it") from None
    size = tuple(frames.shape[-2:])
    metres = torch.nn.functional.interpolate(depth.detach().float()[:, None], size=size, mode="bilinear",
                                             align_corners=False)[:, 0] / depth_scale
    out, rows = [], []
    for b in range(frames.shape[0]):
        g = poses[b].detach().clone()
        g[:, :3, 3] /= depth_scale
        g, r = five_point_poses(frames[b], intrinsics[b], metres[b], g)
        g[:, :3, 3] *= depth_scale
        out.append(g.to(device=poses.device, dtype=poses.dtype))
        rows.append(r)
    return torch.stack(out), rows


def keep_consistent(refined: torch.Tensor, five_point: torch.Tensor, rows: list[list[dict]],
                    depth_scale: float = 1.0) -> torch.Tensor:
    """The refined poses, except where they left the five-point matches' geometry: those revert.

    A neighbour whose five-point pose was used keeps its refined pose while the median Sampson
    error of its inlier matches under it is at most ``max(REFINED_FACTOR x`` the five-point
    pose's own ``, REFINED_FLOOR_PX)``; a rotation-only one (its matches carry the network's depth)
    while their median reprojection error through that depth is at most ``REFINED_FACTOR x`` the
    five-point pose's ``+ ROTATION_ONLY_SLACK_PX``, and then the five-point rotation (22 SynthRoom
    pairs of a camera held still: 0.054 degrees off, refined 0.066; the refined translation points
    the better). Else it gets the five-point pose back. Each row
    gets ``refined``: True (kept), False (reverted), None (not a five-point pose).

    Args:
        refined, five_point: ``[B, N, 4, 4]`` keyframe first, relative to the keyframe, translations
            in ``depth_scale`` times metres (:func:`five_point_clip`'s unit).
        rows: :func:`five_point_clip`'s rows, updated in place.

    Returns:
        ``[B, N, 4, 4]`` like ``refined``.
    """
    out = refined.clone()
    for b, clip_rows in enumerate(rows):
        for row in clip_rows:
            m = row.get("matches")
            row["refined"] = None
            if not row["used"] or m is None:
                continue
            j = row["frame"]
            g = refined[b, j].detach().double().cpu().numpy()
            if m.depth is None:
                error = float(np.median(sampson_error(m.points0, m.points1, g, m.K)))
                row["refined"] = bool(error <= max(REFINED_FACTOR * m.median_px, REFINED_FLOOR_PX))
            else:
                g = g.copy()  # the refined tensor's own memory where it is float64 on the CPU
                g[:3, 3] /= depth_scale
                error = float(np.median(reprojection_error(m.points0, m.points1, g, m.K, m.depth)))
                row["refined"] = bool(error <= REFINED_FACTOR * m.median_px + ROTATION_ONLY_SLACK_PX)
            if not row["refined"]:
                out[b, j] = five_point[b, j]
            elif m.depth is not None:  # a turn on the spot: the matches' rotation, the refined translation
                out[b, j, :3, :3] = five_point[b, j, :3, :3]
    return out
