"""The files ``deepv2cd predict`` writes: one folder per keyframe and the trajectory.

Layout of an output folder::

    index.html                 every output below, per keyframe (self-contained page)
    summary.json               input, model, windows, per-keyframe statistics and file names
    trajectory_kitti.txt       all frames, KITTI odometry format (camera-to-world, first frame = identity)
    trajectory_tum.txt         all frames, TUM format (timestamp tx ty tz qx qy qz qw, camera-to-world)
    trajectory_frames.txt      frame index and name of each line of the two files above
    trajectory.png             top view of the camera path
    kf_000123/                 one folder per keyframe (its frame index)
        image.png              the keyframe as the model saw it
        depth.png              16-bit PNG, depth in millimetres (0 = none, saturates at 65.535 m)
        depth.npy              float32 metres
        depth_color.png        colourised, with a colour bar
        sigma.npy, sigma_color.png        learned uncertainty (metres), when the model has the head
        entropy.npy, entropy_color.png    entropy of the depth probability volume (nats)
        confidence.npy         the uncertainty head's f in [0, 1], when present
        points.ply             coloured point cloud in the keyframe's camera coordinates
        poses_kitti.txt, poses_tum.txt    the window's frames relative to the keyframe (keyframe = identity)
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from .. import viz
from ..utils.atomic import atomic_path, atomic_write_text
from .depth import save_depth_png, save_npy
from .ply import point_cloud, save_ply
from .poses import camera_motion, rigid_inverse, save_poses_kitti, save_poses_tum


def keyframe_dirname(frame: int) -> str:
    """Folder name of a keyframe's outputs: ``kf_`` and its zero-padded frame index."""
    return f"kf_{frame:06d}"


def write_keyframe(out_dir: str | os.PathLike, result, intrinsics: torch.Tensor, names: Sequence[str],
                   timestamps: Sequence[float], keep: float = 100.0, binary_ply: bool = True) -> dict:
    """Write one keyframe's outputs (see the module docstring) and return its summary entry.

    Args:
        out_dir: the output folder (the keyframe's own folder is made inside).
        result: a :class:`~deepv2cd.predict.KeyframeResult`.
        intrinsics: ``[4]`` in pixels of the prediction.
        names: name of every frame of the sequence (indexed by frame index).
        timestamps: time of every frame in seconds (TUM files).
        keep: percentage of the most certain pixels kept in the point cloud (by sigma, else entropy).
        binary_ply: binary little-endian PLY (else ASCII).

    Returns:
        ``{"frame", "name", "dir", "window", "window_names", "files": {kind: relative path},
        "stats": {...}}``.
    """
    w = result.window
    rel = keyframe_dirname(w.keyframe)
    folder = Path(out_dir) / rel
    folder.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}

    def put(kind: str, name: str) -> Path:
        files[kind] = f"{rel}/{name}"
        return folder / name

    depth = result.depth.numpy()
    valid = np.isfinite(depth) & (depth > 0)
    image = result.image.permute(1, 2, 0).numpy()
    viz.save_rgb_png(put("image", "image.png"), image)
    save_depth_png(put("depth_png", "depth.png"), depth)
    save_npy(put("depth_npy", "depth.npy"), depth)
    viz.save_colormap_png(put("depth_color", "depth_color.png"), depth, "depth [m]", cmap="magma_r",
                          valid=valid, title=f"depth, frame {names[w.keyframe]}")
    if result.sigma is not None:
        save_npy(put("sigma_npy", "sigma.npy"), result.sigma)
        viz.save_colormap_png(put("sigma_color", "sigma_color.png"), result.sigma, "sigma [m]", cmap="inferno",
                              title="learned uncertainty sigma (bright = uncertain)")
    save_npy(put("entropy_npy", "entropy.npy"), result.entropy)
    viz.save_colormap_png(put("entropy_color", "entropy_color.png"), result.entropy, "entropy [nats]",
                          cmap="inferno", title="entropy of the depth distribution (bright = uncertain)")
    if result.confidence is not None:
        save_npy(put("confidence_npy", "confidence.npy"), result.confidence)
    uncertainty = result.sigma if result.sigma is not None else result.entropy
    points, colors, mask = point_cloud(depth, image, intrinsics, uncertainty=uncertainty, keep=keep)
    save_ply(put("ply", "points.ply"), points, colors, binary=binary_ply)
    save_poses_kitti(put("poses_kitti", "poses_kitti.txt"), result.poses)
    save_poses_tum(put("poses_tum", "poses_tum.txt"), result.poses, [timestamps[i] for i in w.indices])

    d = depth[valid]
    stats = {
        "depth_min": float(d.min()) if d.size else 0.0,
        "depth_median": float(np.median(d)) if d.size else 0.0,
        "depth_max": float(d.max()) if d.size else 0.0,
        "sigma_mean": float(result.sigma.mean()) if result.sigma is not None else None,
        "entropy_mean": float(result.entropy.mean()),
        "points": int(points.shape[0]),
        "points_kept_by": ("sigma" if result.sigma is not None else "entropy") if keep < 100 else "all",
        "keep_percent": float(keep),
    }
    return {
        "frame": w.keyframe, "name": names[w.keyframe], "dir": rel, "window": list(w.indices),
        "window_names": [names[i] for i in w.indices], "files": files, "stats": stats,
        "motion": [dict(m, frame=w.indices[m["frame"]]) for m in camera_motion(result.poses, w.position)],
    }


def save_trajectory_png(path: str | os.PathLike, poses, keyframes: Sequence[int] = (), labels=None) -> None:
    """Top view (x right, z forward, metres) of the camera centres of world-to-camera ``poses [F, 4, 4]``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    c2w = rigid_inverse(np.asarray(poses, dtype=np.float64))
    centres = c2w[:, :3, 3]
    fig, ax = plt.subplots(figsize=(5, 5), dpi=110)
    ax.plot(centres[:, 0], centres[:, 2], "-", color="0.6", lw=1)
    ax.scatter(centres[:, 0], centres[:, 2], s=8, c=np.arange(len(centres)), cmap="viridis", zorder=3,
               label="frames")
    k = [i for i in keyframes if 0 <= i < len(centres)]
    if k:
        ax.scatter(centres[k, 0], centres[k, 2], s=40, facecolors="none", edgecolors="crimson", zorder=4,
                   label="keyframes")
    for i, (x, _, z) in enumerate(centres):
        if labels is not None and len(centres) <= 12:
            ax.annotate(str(labels[i]), (x, z), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("x [m] (right)")
    ax.set_ylabel("z [m] (forward)")
    ax.set_title("camera path, top view (first frame at the origin)", fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, bbox_inches="tight")
    plt.close(fig)


def write_trajectory(out_dir: str | os.PathLike, frames: Sequence[int], poses: torch.Tensor, names: Sequence[str],
                     timestamps: Sequence[float], keyframes: Sequence[int]) -> dict:
    """Write the chained trajectory of ``frames`` (world-to-camera ``poses [F, 4, 4]``) and return file names."""
    out = Path(out_dir)
    save_poses_kitti(out / "trajectory_kitti.txt", poses)
    save_poses_tum(out / "trajectory_tum.txt", poses, [timestamps[i] for i in frames])
    atomic_write_text(out / "trajectory_frames.txt",
                      "# line frame_index name (line order of trajectory_kitti.txt and trajectory_tum.txt)\n"
                      + "".join(f"{n} {i} {names[i]}\n" for n, i in enumerate(frames)))
    position = {f: n for n, f in enumerate(frames)}
    save_trajectory_png(out / "trajectory.png", poses.numpy(), [position[k] for k in keyframes if k in position],
                        labels=[names[i] for i in frames])
    return {"kitti": "trajectory_kitti.txt", "tum": "trajectory_tum.txt", "frames": "trajectory_frames.txt",
            "plot": "trajectory.png"}
