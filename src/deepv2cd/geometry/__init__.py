"""Geometry core: SE3, pinhole camera, reprojection and warping, Gauss-Newton pose update.

Conventions (DESIGN.md section 2): poses are world-to-camera 4x4 matrices, tangent vectors are
``[v, w]`` (translation first) applied on the left, intrinsics are ``[fx, fy, cx, cy]`` with pixel
centres at integer coordinates.
"""

from .camera import (
    backproject,
    crop_intrinsics,
    flip_intrinsics,
    flip_poses,
    induced_flow,
    intrinsics_matrix,
    pixel_grid,
    project,
    reproject,
    resize_intrinsics,
    rotation_homography,
    scale_intrinsics,
    transform_points,
    translation_parallax,
)
from .direct import PhotometricRefinement, refine_poses_photometric, uncertainty_weights
from .se3 import (
    relative_pose,
    rotation_angle,
    se3_adjoint,
    se3_compose,
    se3_exp,
    se3_inverse,
    se3_log,
    se3_midpoint,
    skew,
    so3_exp,
    so3_log,
)
from .solver import frame_graph, gauss_newton_step, pose_update, projection_jacobian
from .warp import rotate_view, sample, warp

__all__ = [
    "backproject", "crop_intrinsics", "flip_intrinsics", "flip_poses", "induced_flow", "intrinsics_matrix",
    "pixel_grid",
    "project", "reproject", "resize_intrinsics", "rotation_homography", "scale_intrinsics", "transform_points",
    "translation_parallax",
    "relative_pose", "rotation_angle", "se3_adjoint", "se3_compose", "se3_exp", "se3_inverse", "se3_log",
    "se3_midpoint", "skew", "so3_exp", "so3_log", "frame_graph", "gauss_newton_step", "pose_update", "rotate_view",
    "projection_jacobian", "sample", "warp", "PhotometricRefinement", "refine_poses_photometric",
    "uncertainty_weights",
]
