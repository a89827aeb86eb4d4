"""Depth, uncertainty and poses for a whole sequence: the sliding-window runner.

A short input (at most ``frames`` frames) is one clip. A longer one is cut into windows of
``frames`` consecutive frames, one per keyframe: keyframes every ``stride`` frames, each in the
middle of its window (windows are shifted inwards at the ends of the sequence). Every window is
one call of ``model.predict``; it gives the keyframe's depth, sigma and entropy and the poses of
the window's frames relative to the keyframe. Consecutive keyframes share a window, which chains
the windows into one trajectory.

Example:
    >>> from deepv2cd import DeepV2cD
    >>> from deepv2cd.data import ImageFolder
    >>> model = DeepV2cD.from_pretrained("weights/deepv2cd-driving")          # doctest: +SKIP
    >>> video = ImageFolder("drive.mp4", size=(model.config.height, model.config.width))  # doctest: +SKIP
    >>> windows = plan_windows(len(video), frames=5, stride=2)                         # doctest: +SKIP
    >>> results = list(run_windows(model, video, video.intrinsics, windows))           # doctest: +SKIP
    >>> frames, poses = chain_trajectory([(r.window, r.poses) for r in results])       # doctest: +SKIP
"""

from __future__ import annotations

import inspect
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import torch

from .geometry import rotation_angle, se3_inverse, se3_midpoint, translation_parallax, warp
from .io.poses import camera_motion  # noqa: F401  (public here too, as before)


@dataclass(frozen=True)
class Window:
    """Frames of one model call.

    Attributes:
        indices: frame indices in time order.
        keyframe: the keyframe's frame index (one of ``indices``).
    """

    indices: tuple[int, ...]
    keyframe: int

    @property
    def position(self) -> int:
        """The keyframe's position in :attr:`indices`."""
        return self.indices.index(self.keyframe)


def _centred(num_frames: int, frames: int, keyframe: int) -> Window:
    start = min(max(keyframe - frames // 2, 0), max(num_frames - frames, 0))
    return Window(tuple(range(start, min(start + frames, num_frames))), keyframe)


def plan_windows(num_frames: int, frames: int, stride: int | None = None,
                 keyframe: int | None = None) -> list[Window]:
    """The windows for a sequence of ``num_frames`` frames.

    Args:
        num_frames: length of the sequence.
        frames: frames per window (the clip length N).
        stride: frames between consecutive keyframes (default ``max(1, frames // 2)``).
        keyframe: the keyframe when only one is wanted. A sequence of at most ``frames`` frames is
            always one window of all frames, with this keyframe (default 0).

    Returns:
        Windows in keyframe order.

    Example:
        >>> [(w.indices, w.keyframe) for w in plan_windows(7, frames=3, stride=1)][:3]
        [((0, 1, 2), 0), ((0, 1, 2), 1), ((1, 2, 3), 2)]
    """
    if num_frames < 2:
        raise ValueError(f"num_frames: a clip needs at least 2 frames, got {num_frames}")
    if frames < 2:
        raise ValueError(f"frames: a window needs at least 2 frames, got {frames}")
    if keyframe is not None and not 0 <= keyframe < num_frames:
        raise ValueError(f"keyframe: expected a frame index in [0, {num_frames - 1}], got {keyframe}")
    if num_frames <= frames:
        return [Window(tuple(range(num_frames)), 0 if keyframe is None else keyframe)]
    if keyframe is not None:
        return [_centred(num_frames, frames, keyframe)]
    stride = max(1, frames // 2) if stride is None else stride
    if stride < 1:
        raise ValueError(f"stride: expected a positive integer, got {stride}")
    windows = [_centred(num_frames, frames, k) for k in range(0, num_frames, stride)]
    for a, b in zip(windows, windows[1:]):
        if b.keyframe not in a.indices and a.keyframe not in b.indices:
            raise ValueError(f"stride: {stride} is too large for {frames}-frame windows: consecutive keyframes "
                             f"must share a window to chain the trajectory (use --stride <= {frames // 2})")
    return windows


@dataclass
class KeyframeResult:
    """One window's prediction.

    Attributes:
        window: the frames used.
        image: ``[3, H, W]`` the keyframe, 0-255.
        depth: ``[H, W]`` metres.
        sigma: ``[H, W]`` learned uncertainty in metres, or None for a model without the head.
        entropy: ``[H, W]`` entropy of the depth probability volume (nats).
        confidence: ``[H, W]`` f in [0, 1], or None.
        poses: ``[n, 4, 4]`` world-to-camera poses of ``window.indices`` (time order) in the
            keyframe's camera coordinates: the keyframe's pose is the identity.
        five_point: with five-point poses, one row per neighbour (``Prediction.five_point``,
            ``frame`` as a position in ``window.indices``); None otherwise.
    """

    window: Window
    image: torch.Tensor
    depth: torch.Tensor
    sigma: torch.Tensor | None
    entropy: torch.Tensor
    confidence: torch.Tensor | None
    poses: torch.Tensor
    five_point: list[dict] | None = None


def _field(pred, name: str, b: int):
    value = getattr(pred, name, None)
    return None if value is None else value[b].detach().float().cpu()


def _batches(windows: Sequence[Window], batch_size: int) -> Iterator[list[Window]]:
    # One model call takes one keyframe position, so only windows alike in length and position batch.
    batch: list[Window] = []
    for w in windows:
        if batch and (len(batch) == batch_size or (len(w.indices), w.position) !=
                      (len(batch[0].indices), batch[0].position)):
            yield batch
            batch = []
        batch.append(w)
    if batch:
        yield batch


def run_windows(model, frames, intrinsics: torch.Tensor, windows: Sequence[Window], iterations: int | None = None,
                mode: str = "keyframe", batch_size: int = 1, progress: bool = False,
                precision: str = "auto", refine_poses: bool | None = None,
                poses: torch.Tensor | None = None, pose_source: str | None = None,
                match_frames=None) -> Iterator[KeyframeResult]:
    """Run ``model.predict`` on every window, yielding results as they come (long videos stream).

    Args:
        model: a :class:`~deepv2cd.DeepV2cD` (anything with its ``predict``).
        frames: ``[T, 3, H, W]`` tensor 0-255, or an object with ``images(indices)`` such as
            :class:`~deepv2cd.data.ImageFolder`.
        intrinsics: ``[4]`` in pixels of ``frames``.
        windows: from :func:`plan_windows`.
        iterations: coupled iterations (None: the model's default).
        mode: ``"keyframe"`` or ``"global"`` pose optimisation.
        batch_size: windows per model call.
        progress: show a progress bar on stderr.
        precision: ``"auto"``, ``"fp32"`` or ``"bf16"`` (see :meth:`~deepv2cd.DeepV2cD.predict`).
        refine_poses: photometric pose refinement on or off (None: the model's setting; see
            :meth:`~deepv2cd.DeepV2cD.predict`).
        poses: known world-to-camera poses of every frame ``[T, 4, 4]`` in metres (None: the
            model's own): each window's depth is predicted with them, and its poses are these.
        pose_source: ``"five-point"`` or ``"network"`` (None: the model's default; see
            :meth:`~deepv2cd.DeepV2cD.predict`).
        match_frames: the same frames read larger (an object with ``images(indices)``), given to
            ``predict`` as ``alignment_images``: the five-point poses match them.
    """
    from tqdm.auto import tqdm

    if mode not in ("keyframe", "global"):
        raise ValueError(f"mode: expected 'keyframe' or 'global', got {mode!r}")
    if batch_size < 1:
        raise ValueError(f"batch_size: expected a positive integer, got {batch_size}")
    load = frames.images if hasattr(frames, "images") else (lambda idx: frames[list(idx)])
    K = torch.as_tensor(intrinsics, dtype=torch.float32).reshape(4)
    extra = predict_options(model, precision, refine_poses, pose_source)
    if poses is not None:
        if "poses" not in inspect.signature(model.predict).parameters:
            raise ValueError(f"poses: {type(model).__name__}.predict takes no known poses")
        if mode == "global":
            raise ValueError("mode: the poses are given, there is no pose graph to optimise ('global')")
        poses = torch.as_tensor(poses, dtype=torch.float64)
        last = max(max(w.indices) for w in windows)
        if poses.dim() != 3 or poses.shape[1:] != (4, 4) or len(poses) <= last:
            raise ValueError(f"poses: expected [T, 4, 4] with T > {last} (one per frame), got {list(poses.shape)}")
    bar = tqdm(total=len(windows), desc="predict", unit="keyframe", disable=not progress, leave=False)
    try:
        for batch in _batches(windows, batch_size):
            images = torch.stack([load(w.indices) for w in batch])
            if poses is not None:
                extra["poses"] = torch.stack([poses[list(w.indices)] for w in batch])
            if match_frames is not None:
                extra["alignment_images"] = torch.stack([match_frames.images(w.indices) for w in batch])
            with torch.no_grad():
                pred = model.predict(images, K.expand(len(batch), 4), iterations=iterations,
                                     keyframe=batch[0].position, mode=mode, **extra)
            for b, w in enumerate(batch):
                yield KeyframeResult(
                    window=w, image=images[b, w.position], depth=_field(pred, "depth", b),
                    sigma=_field(pred, "sigma", b), entropy=_field(pred, "entropy", b),
                    confidence=_field(pred, "confidence", b), poses=pred.poses[b].detach().cpu().double(),
                    five_point=None if getattr(pred, "five_point", None) is None else pred.five_point[b],
                )
            bar.update(len(batch))
    finally:
        bar.close()


def chain_trajectory(window_poses: Iterable[tuple[Window, torch.Tensor]]) -> tuple[list[int], torch.Tensor]:
    """One trajectory from the windows' relative poses.

    Keyframe ``k_w`` gets ``G_{k_w} = S_w G_{k_{w-1}}``: the step ``S_w`` is the previous window's
    ``g^{w-1}_{k_w}`` and the window's own ``inv(g^w_{k_{w-1}})``, halfway between the two where both
    windows hold both keyframes (:func:`~deepv2cd.geometry.se3_midpoint`); every other frame takes its
    pose from the window with the nearest keyframe, ``G_j = g^w_j G_{k_w}``. The world is then moved
    to the first frame's camera (its pose is the identity), as KITTI odometry files have it. The
    windows' scales are not aligned: each window's translation is in the model's metric estimate.

    Args:
        window_poses: ``(window, poses [n, 4, 4])`` in keyframe order, poses world-to-camera in
            the keyframe's coordinates, in the window's time order.

    Returns:
        ``(frame indices sorted, poses [F, 4, 4] float64 world-to-camera)`` for every frame in a window.
    """
    items = [(w, torch.as_tensor(p, dtype=torch.float64)) for w, p in window_poses]
    if not items:
        raise ValueError("window_poses: no windows")
    key_pose = [torch.eye(4, dtype=torch.float64)]
    for (wa, pa), (wb, pb) in zip(items, items[1:]):
        steps = ([pa[wa.indices.index(wb.keyframe)]] if wb.keyframe in wa.indices else []) + (
            [se3_inverse(pb[wb.indices.index(wa.keyframe)])] if wa.keyframe in wb.indices else [])
        if not steps:
            raise ValueError(f"windows around keyframes {wa.keyframe} and {wb.keyframe} share no keyframe")
        # two measurements of one step (SynthRoom's blurred walks: ATE 0.0169 -> 0.0137 m, RPE 0.52 -> 0.41 deg)
        key_pose.append((se3_midpoint(*steps) if len(steps) == 2 else steps[0]) @ key_pose[-1])
    frames = sorted({i for w, _ in items for i in w.indices})
    poses = []
    for j in frames:
        w_best = min((n for n, (w, _) in enumerate(items) if j in w.indices),
                     key=lambda n: (abs(items[n][0].keyframe - j), n))
        w, p = items[w_best]
        poses.append(p[w.indices.index(j)] @ key_pose[w_best])
    G = torch.stack(poses)
    return frames, G @ se3_inverse(G[0])[None]


def photometric_error(images: torch.Tensor, depth: torch.Tensor, poses: torch.Tensor, intrinsics: torch.Tensor,
                      keyframe: int) -> dict[str, float]:
    """Geometric consistency of a prediction: the keyframe against its neighbours warped into it.

    Every neighbour j is warped into the keyframe with the predicted depth and ``g_j inv(g_key)``;
    the mean absolute difference (0-255 grey levels, averaged over colour channels) is taken over the
    pixels valid under that warp. The same pixels are compared with identity poses (the neighbour
    as it is) and with the predicted poses but a constant depth (the median of the prediction).

    Args:
        images: ``[n, 3, H, W]`` 0-255 in time order; depth: ``[H, W]``; poses: ``[n, 4, 4]``;
        intrinsics: ``[4]``; keyframe: the keyframe's position in ``images``.

    Returns:
        ``{"predicted", "identity", "constant_depth", "valid_fraction"}`` averaged over neighbours.
    """
    n = images.shape[0]
    K = torch.as_tensor(intrinsics, dtype=torch.float32).reshape(1, 4)
    d = depth.float()[None]
    key = images[keyframe].float()[None]
    flat = torch.full_like(d, float(d[d > 0].median()) if (d > 0).any() else 1.0)
    g = poses.double()
    sums = {"predicted": 0.0, "identity": 0.0, "constant_depth": 0.0, "valid_fraction": 0.0}
    for j in range(n):
        if j == keyframe:
            continue
        T = (g[j] @ se3_inverse(g[keyframe])).float()[None]
        img_j = images[j].float()[None]
        warped, valid = warp(img_j, d, T, K)
        warped_flat, _ = warp(img_j, flat, T, K)
        m = valid[0]
        count = max(int(m.sum()), 1)

        def err(x, m=m, count=count):
            return float((x[0] - key[0]).abs().mean(0)[m].sum()) / count

        sums["predicted"] += err(warped)
        sums["identity"] += err(img_j)
        sums["constant_depth"] += err(warped_flat)
        sums["valid_fraction"] += float(m.float().mean())
    return {k: v / max(n - 1, 1) for k, v in sums.items()}


def keyframe_parallax(depth: torch.Tensor, poses: torch.Tensor, intrinsics: torch.Tensor, keyframe: int) -> float:
    """The parallax the depth could rest on: for the neighbour whose translation moves the keyframe's
    pixels most, the median of that displacement (:func:`~deepv2cd.geometry.translation_parallax`).

    Args:
        depth: ``[H, W]`` the keyframe's depth; poses: ``[n, 4, 4]`` world-to-camera poses of the
            window (same length unit); intrinsics: ``[4]`` for ``depth``'s size; keyframe: its
            position in ``poses``.

    Returns:
        Pixels of ``depth``'s size (0 for a window with no neighbour).
    """
    d = depth.double()[None]
    K = torch.as_tensor(intrinsics, dtype=torch.float64).reshape(1, 4)
    g = poses.double()
    best = 0.0
    for j in range(g.shape[0]):
        if j != keyframe:
            p, valid = translation_parallax(d, (g[j] @ se3_inverse(g[keyframe]))[None], K, return_valid=True)
            if valid.any():
                best = max(best, float(p[valid].median()))
    return best


def window_turn(poses: torch.Tensor) -> float:
    """How far the camera turns between consecutive frames of a window, at most.

    Args:
        poses: ``[n, 4, 4]`` world-to-camera poses of the window's frames in time order.

    Returns:
        Degrees (0 for a window of one frame).

    Example:
        >>> from deepv2cd.geometry import se3_exp
        >>> xi = torch.tensor([[0.0] * 6, [0.1, 0, 0, 0, 0.1, 0], [0.2, 0, 0, 0, 0.3, 0]], dtype=torch.float64)
        >>> round(window_turn(se3_exp(xi)), 4)  # 0.1 rad, then 0.2 rad about y
        11.4592
    """
    g = poses.double()
    if len(g) < 2:
        return 0.0
    return float(torch.rad2deg(rotation_angle(g[1:] @ se3_inverse(g[:-1]))).max())


def range_end_share(depth: torch.Tensor, min_depth: float, max_depth: float, margin: float = 0.05) -> float:
    """Share of pixels whose depth lies within ``margin`` of the range's length from either end.

    A model shown a scene outside the depth range it was trained for (a room for the driving model,
    a street for the indoor one) piles its depth up at the nearest or furthest hypothesis.

    Example:
        >>> range_end_share(torch.tensor([1.0, 2.0, 40.0, 80.0]), 1.0, 80.0)
        0.75
    """
    span = (max_depth - min_depth) * margin
    d = torch.as_tensor(depth).double()
    return float(((d <= min_depth + span) | (d >= max_depth - span)).double().mean())


def predict_options(model, precision: str = "auto", refine_poses: bool | None = None,
                    pose_source: str | None = None) -> dict:
    """The keyword arguments of ``model.predict`` for these options, those it takes.

    Models of other kinds (wrappers, baselines) may take neither a precision, ``refine_poses`` nor
    ``pose_source``; asking such a model for one is an error rather than silently ignored.
    """
    params = inspect.signature(model.predict).parameters
    out = {"precision": precision} if "precision" in params else {}
    if refine_poses is not None:
        if "refine_poses" not in params:
            raise ValueError(f"refine_poses: {type(model).__name__}.predict has no photometric pose refinement")
        out["refine_poses"] = refine_poses
    if pose_source is not None:
        if "pose_source" not in params:
            raise ValueError(f"pose_source: {type(model).__name__}.predict has no choice of pose source")
        out["pose_source"] = pose_source
    return out


def pose_refinement_used(model, refine_poses: bool | None = None) -> bool:
    """Whether ``predict`` refines poses photometrically: the option, else the model's setting."""
    if refine_poses is not None:
        return bool(refine_poses)
    return bool(getattr(getattr(model, "config", None), "photometric_refinement", False))


def pose_source_used(model, asked: str | None = None) -> str | None:
    """Where ``predict`` takes the poses from: ``asked`` if given, else the default of
    ``model.predict`` (``"five-point"`` for :class:`~deepv2cd.DeepV2cD`; None: it has no such choice)."""
    if asked is not None:
        return asked
    param = inspect.signature(model.predict).parameters.get("pose_source")
    return None if param is None else param.default


def pose_refinement_label(model, refine_poses: bool | None = None) -> str:
    """``"none"``, ``"photometric"`` or ``"photometric, sigma-weighted"``: what ``predict`` runs."""
    if not pose_refinement_used(model, refine_poses):
        return "none"
    cfg = getattr(model, "config", None)
    weighted = getattr(cfg, "sigma_weighted_refinement", False) and getattr(cfg, "uncertainty_head", False)
    return "photometric, sigma-weighted" if weighted else "photometric"


def predict_sequence(model, frames, intrinsics: torch.Tensor, out_dir, windows: Sequence[Window],
                     names: Sequence[str], timestamps: Sequence[float], iterations: int | None = None,
                     mode: str = "keyframe", keep: float = 100.0, binary_ply: bool = True, batch_size: int = 1,
                     progress: bool = False, keep_results: bool = False, precision: str = "auto",
                     refine_poses: bool | None = None, poses: torch.Tensor | None = None,
                     pose_source: str | None = None, match_frames=None) -> dict:
    """Run every window and write all outputs (see :mod:`deepv2cd.io.outputs`) into ``out_dir``.

    Keyframes are written as they are predicted, so a long video never holds more than one batch of
    results in memory (unless ``keep_results``).

    Args:
        model, frames, intrinsics, windows, iterations, mode, batch_size, progress, precision,
            refine_poses, poses, pose_source, match_frames: as for :func:`run_windows` (with known
            poses the trajectory is theirs, moved to the first frame).
        out_dir: an existing folder (the command line builds it under a temporary name).
        names: every frame's name; timestamps: every frame's time in seconds.
        keep: percentage of the most certain pixels kept in the point clouds.
        binary_ply: binary PLY (else ASCII).
        keep_results: also return the :class:`KeyframeResult` objects.

    Returns:
        ``{"keyframes": [summary entries], "trajectory": {file names, "frames": [...]},
        "results": [...] (with keep_results)}``.
    """
    from .io.outputs import write_keyframe, write_trajectory

    entries, window_poses, kept = [], [], []
    cfg = getattr(model, "config", None)
    for result in run_windows(model, frames, intrinsics, windows, iterations=iterations, mode=mode,
                              batch_size=batch_size, progress=progress, precision=precision,
                              refine_poses=refine_poses, poses=poses, pose_source=pose_source,
                              match_frames=match_frames):
        entries.append(write_keyframe(out_dir, result, intrinsics, names, timestamps, keep=keep,
                                      binary_ply=binary_ply))
        if hasattr(cfg, "min_depth") and hasattr(cfg, "max_depth"):
            entries[-1]["stats"]["at_range_ends"] = range_end_share(result.depth, cfg.min_depth, cfg.max_depth)
        entries[-1]["stats"]["parallax_px"] = keyframe_parallax(result.depth, result.poses, intrinsics,
                                                                result.window.position)
        entries[-1]["stats"]["turn_deg"] = window_turn(result.poses)
        if result.five_point is not None:  # how many neighbours the five-point poses posed, and from tracks
            used = [r for r in result.five_point if r["used"]]
            entries[-1]["stats"].update(five_point_frames=len(used),
                                        tracked_frames=sum(r.get("matcher") == "tracks" for r in used))
        window_poses.append((result.window, result.poses))
        if keep_results:
            kept.append(result)
    traj_frames, traj_poses = chain_trajectory(window_poses)
    trajectory = write_trajectory(out_dir, traj_frames, traj_poses, names, timestamps,
                                  [w.keyframe for w, _ in window_poses])
    trajectory["frame_indices"] = traj_frames
    out = {"keyframes": entries, "trajectory": trajectory}
    if keep_results:
        out["results"] = kept
    return out
