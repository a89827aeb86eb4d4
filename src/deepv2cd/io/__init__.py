"""Writing and reading predictions: depth PNG/npy, PLY point clouds, KITTI/TUM poses, the HTML page."""

from .depth import depth_to_uint16, read_depth_png, save_depth_png, save_npy
from .page import Section, table, write_index
from .ply import keep_mask, point_cloud, read_ply, save_ply
from .poses import (
    quaternion_to_rotation,
    read_poses_kitti,
    read_poses_tum,
    rigid_inverse,
    rotation_to_quaternion,
    save_poses_kitti,
    save_poses_tum,
)

__all__ = [
    "depth_to_uint16", "read_depth_png", "save_depth_png", "save_npy", "Section", "table", "write_index",
    "keep_mask", "point_cloud", "read_ply", "save_ply", "quaternion_to_rotation", "read_poses_kitti",
    "read_poses_tum", "rigid_inverse", "rotation_to_quaternion", "save_poses_kitti", "save_poses_tum",
]
