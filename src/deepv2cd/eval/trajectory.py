"""Whole-sequence trajectories against ground truth: ATE and RPE as the ``evo`` package computes them.

The model predicts each window's poses relative to its keyframe; :func:`~deepv2cd.predict.chain_trajectory`
joins consecutive windows into one trajectory (the ``predict`` command's own). That trajectory is
compared with the ground truth as TUM's benchmark and ``evo`` do (Sturm et al., IROS 2012):

- **ATE**: the camera centres are aligned to the ground truth with a similarity transform (Umeyama,
  ``evo_ape --align --correct_scale``: a monocular trajectory has no scale of its own) and the RMSE
  of the remaining translation differences is reported, in metres, with the fitted scale;
- **RPE**: the motion between frames ``delta`` apart, compared after the same scale, as
  ``evo_rpe --delta 1 --delta_unit f``: the RMSE of the translation part (metres) and of the
  rotation angle (degrees).

Example:
    >>> errors = trajectory_errors(predicted_w2c, gt_w2c)     # doctest: +SKIP
    >>> errors["ate_m"], errors["rpe_deg"]                    # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np
import torch

from ..io.poses import rigid_inverse


def _need_evo():
    try:
        from evo.core import metrics
        from evo.core.geometry import GeometryException
        from evo.core.trajectory import PosePath3D
    except ImportError:
        raise ImportError("trajectory errors need the evo package: pip install 'deepv2cd[lidar]'") from None
    return metrics, GeometryException, PosePath3D


def nearest_rigid(w2c: np.ndarray) -> np.ndarray:
    """``[F, 4, 4]`` poses with each rotation replaced by the nearest rotation matrix (SVD, float64).

    Poses chained in float32 drift from orthonormality by about 1e-7 a product, and ``evo`` refuses
    rotations further than 1e-8 from it. The change is that small: no error moves measurably.
    """
    g = np.array(w2c, dtype=np.float64)
    u, _, vt = np.linalg.svd(g[:, :3, :3])
    flip = np.sign(np.linalg.det(u @ vt))  # a reflection's nearest rotation flips the last axis
    u[:, :, 2] *= flip[:, None]
    g[:, :3, :3] = u @ vt
    return g


def trajectory_errors(estimate: np.ndarray | torch.Tensor, reference: np.ndarray | torch.Tensor,
                      delta: int = 1, correct_scale: bool = True) -> dict:
    """ATE (aligned) and RPE of a trajectory, both world-to-camera ``[F, 4, 4]``, frame by frame.

    Args:
        correct_scale: align with a similarity (a monocular estimate) or a rigid motion (a metric one).

    Returns:
        ``{"frames", "ate_m", "ate_scale", "alignment", "rpe_m", "rpe_deg", "identity_rpe_deg", "delta"}``;
        ``alignment`` is ``"sim3"`` (``"se3"`` without ``correct_scale``), or ``"origin"`` (first poses
        aligned, the scale by least squares) when the camera centres lie on a line or at one point
        and no fit is unique.
    """
    metrics, GeometryException, PosePath3D = _need_evo()
    est_w2c = np.asarray(estimate, dtype=np.float64)
    ref_w2c = np.asarray(reference, dtype=np.float64)
    if est_w2c.shape != ref_w2c.shape or est_w2c.ndim != 3 or est_w2c.shape[1:] != (4, 4):
        raise ValueError(f"estimate, reference: expected two [F, 4, 4] trajectories, got {list(est_w2c.shape)} "
                         f"and {list(ref_w2c.shape)}")
    if not (np.isfinite(est_w2c).all() and np.isfinite(ref_w2c).all()):
        raise ValueError("estimate, reference: the trajectories hold NaN or infinite values")
    est_w2c, ref_w2c = nearest_rigid(est_w2c), nearest_rigid(ref_w2c)
    if len(est_w2c) <= delta:
        raise ValueError(f"a trajectory of {len(est_w2c)} frames has no frame pairs {delta} apart")
    ref = PosePath3D(poses_se3=list(rigid_inverse(ref_w2c)))
    est = PosePath3D(poses_se3=list(rigid_inverse(est_w2c)))
    try:
        _, _, scale = est.align(ref, correct_scale=correct_scale)
        alignment = "sim3" if correct_scale else "se3"
    except GeometryException:
        est.align_origin(ref)
        scale = 1.0
        if correct_scale:
            c_est, c_ref = est.positions_xyz - est.positions_xyz[0], ref.positions_xyz - ref.positions_xyz[0]
            denom = float((c_est**2).sum())
            scale = float((c_est * c_ref).sum() / denom) if denom > 0 else 1.0
            est.scale(scale)
        alignment = "origin"
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    out = {"frames": int(len(est_w2c)), "ate_m": float(ape.get_statistic(metrics.StatisticsType.rmse)),
           "ate_scale": float(scale), "alignment": alignment, "delta": int(delta)}
    for relation, key in ((metrics.PoseRelation.translation_part, "rpe_m"),
                          (metrics.PoseRelation.rotation_angle_deg, "rpe_deg")):
        rpe = metrics.RPE(relation, delta=delta, delta_unit=metrics.Unit.frames, all_pairs=False)
        rpe.process_data((ref, est))
        out[key] = float(rpe.get_statistic(metrics.StatisticsType.rmse))
    # the baseline a method must beat: a camera that never moves (translation only; no scale to fit)
    still = np.tile(np.eye(4), (len(ref_w2c), 1, 1))
    rpe_still = metrics.RPE(metrics.PoseRelation.rotation_angle_deg, delta=delta, delta_unit=metrics.Unit.frames,
                            all_pairs=False)
    rpe_still.process_data((ref, PosePath3D(poses_se3=list(still))))
    out["identity_rpe_deg"] = float(rpe_still.get_statistic(metrics.StatisticsType.rmse))
    return out


def sequence_trajectory(model, frames: torch.Tensor, intrinsics: torch.Tensor, window: int | None = None,
                        stride: int | None = None, iterations: int | None = None,
                        precision: str = "auto", refine_poses: bool | None = None) -> torch.Tensor:
    """The chained world-to-camera trajectory ``[T, 4, 4]`` (world = frame 0) of ``frames`` ``[T, 3, H, W]``."""
    from ..predict import chain_trajectory, plan_windows, run_windows

    windows = plan_windows(len(frames), window or model.config.frames, stride)
    results = run_windows(model, frames, intrinsics, windows, iterations=iterations, precision=precision,
                          refine_poses=refine_poses)
    indices, poses = chain_trajectory((r.window, r.poses) for r in results)
    if indices != list(range(len(frames))):
        raise ValueError("the windows do not cover every frame")
    return poses
