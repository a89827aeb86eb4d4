"""Render a room's frames: ray cast the frame's snapshot, shade, auto-expose once per clip, add noise.

Example:
    >>> import numpy as np
    >>> from deepv2cd.data.synthroom.sampling import sample_room
    >>> clip = render_room(sample_room(np.random.default_rng(0)), (24, 32), np.random.default_rng(1))
    >>> clip.images.shape, clip.depth.shape
    ((5, 24, 32, 3), (5, 24, 32))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..synthdrive.render import _expose, cast_pixels, intrinsics_for
from .scene import RoomScene
from .sensor import simulate_rgbd
from .shading import room_surface, shade

_LUMA = np.array([0.2126, 0.7152, 0.0722], np.float32)


@dataclass
class RenderedRoom:
    """All frames of a room clip in temporal order, with per-frame ground truth.

    Attributes:
        images: ``[T, H, W, 3]`` float32 in [0, 255] (integer values).
        depth: ``[T, H, W]`` float32 true z-depth in metres (0 = none).
        sensor: temporal index -> ``[H, W]`` simulated RGB-D depth (0 = hole).
        dynamic: ``[T, H, W]`` bool, pixels of walkers and swinging doors.
        shiny: ``[T, H, W]`` bool, glass, screens and metal.
        luma: ``[T, H, W]`` float32 albedo luminance; ``incidence``: |cos| of view ray and normal.
        poses: ``[T, 4, 4]`` world-to-camera; ``intrinsics``: ``[4]``; ``key``: the keyframe.
        motion: the kind of camera motion.
    """

    images: np.ndarray
    depth: np.ndarray
    dynamic: np.ndarray
    shiny: np.ndarray
    luma: np.ndarray
    incidence: np.ndarray
    poses: np.ndarray
    intrinsics: np.ndarray
    key: int
    motion: str
    sensor: dict

    @property
    def num_frames(self) -> int:
        return self.images.shape[0]

    def order(self) -> list[int]:
        """Temporal indices with the keyframe first, then the others in time order."""
        return [self.key] + [t for t in range(self.num_frames) if t != self.key]


def render_room_frame(scene: RoomScene, pose: np.ndarray, tau: float, intrinsics, size: tuple[int, int]) -> dict:
    """Linear radiance and ground truth of one frame (``radiance [H, W, 3]``, ``depth``, ``ids``,
    ``shiny``, ``luma``, ``incidence``)."""
    h, w = size
    snap = scene.at(tau)
    # the room is closed: every ray hits, unless it leaves by a gap
    _, t, ids, hit, P, rays = cast_pixels(snap, pose, 0.0, intrinsics, size)
    flat = ids.reshape(-1)
    d, tt = rays.d, rays.t
    surf = room_surface(snap, scene.floor, flat[hit], P, rays)
    radiance = np.zeros((h * w, 3), np.float32)
    radiance[hit] = shade(surf, P, scene.light)
    depth = np.zeros(h * w, np.float32)
    depth[hit] = tt
    shiny = np.zeros(h * w, bool)
    shiny[hit] = surf.shiny
    luma = np.zeros(h * w, np.float32)
    luma[hit] = surf.albedo @ _LUMA
    incidence = np.zeros(h * w, np.float32)
    incidence[hit] = np.abs((surf.normal * d).sum(1)) / np.linalg.norm(d, axis=1)
    return {"radiance": radiance.reshape(h, w, 3), "depth": depth.reshape(h, w), "ids": ids,
            "shiny": shiny.reshape(h, w), "luma": luma.reshape(h, w), "incidence": incidence.reshape(h, w)}


def render_room(scene: RoomScene, size: tuple[int, int], rng: np.random.Generator,
                sensor_frames: tuple[int, ...] | None = None,
                sensor_seed: tuple[int, ...] | None = None) -> RenderedRoom:
    """Render every frame of ``scene`` at ``size = (H, W)``.

    The exposure is set once per clip so that the keyframe's mean brightness is the light's
    ``brightness`` (an auto-exposure locked for the clip: brightness stays constant across frames).

    Args:
        sensor_frames: temporal indices that get a simulated RGB-D depth (default: the keyframe).
        sensor_seed: entropy of the sensor's holes and noise; frame ``t`` uses
            ``default_rng([*sensor_seed, t])`` (default: ``rng``).
    """
    h, w = size
    if h < 2 or w < 2:
        raise ValueError(f"size: expected (H, W) of at least 2 x 2, got {size}")
    K = intrinsics_for(size, scene.hfov_deg)
    T = len(scene.poses)
    frames = [render_room_frame(scene, scene.poses[i], float(scene.times[i]), K, size) for i in range(T)]
    key_luma = frames[scene.key]["radiance"] @ _LUMA
    exposure = scene.light.brightness / max(float(np.median(key_luma)) * 0.5 + float(key_luma.mean()) * 0.5, 1e-4)
    camera = _Response(exposure, scene.light.gain, scene.light.noise)
    images = np.stack([_expose(fr["radiance"], camera, rng) for fr in frames])
    moving = np.append(scene.moving, False)
    dynamic = np.stack([moving[np.where(fr["ids"] >= 0, fr["ids"], scene.num_primitives)] for fr in frames])
    out = RenderedRoom(images=images, depth=np.stack([fr["depth"] for fr in frames]), dynamic=dynamic,
                       shiny=np.stack([fr["shiny"] for fr in frames]), luma=np.stack([fr["luma"] for fr in frames]),
                       incidence=np.stack([fr["incidence"] for fr in frames]), poses=scene.poses.copy(),
                       intrinsics=K, key=scene.key, motion=scene.motion, sensor={})
    for i in (scene.key,) if sensor_frames is None else sensor_frames:
        noise = rng if sensor_seed is None else np.random.default_rng([*sensor_seed, i])
        out.sensor[i] = simulate_rgbd(out.depth[i], out.luma[i], out.incidence[i], out.shiny[i], noise)
    return out


@dataclass
class _Response:
    """The camera response SynthDrive's exposure function reads."""

    exposure: float
    gain: np.ndarray
    noise: float
