"""Render a scene's frames: ray cast, shade, expose, add sensor noise; dense ground truth per frame.

Example:
    >>> import numpy as np
    >>> from deepv2cd.data.synthdrive import sample_scene
    >>> clip = render_clip(sample_scene(np.random.default_rng(0)), (32, 96), np.random.default_rng(1))
    >>> clip.images.shape, clip.depth.shape
    ((5, 32, 96, 3), (5, 32, 96))
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .lidar import simulate_lidar
from .noise import fbm2
from .raycast import SKY_ID, PixelGrid, cast, primitive_corners
from .scene import Scene, Track
from .shadows import building_shadow, car_shadows
from .textures import CLASS_ID, Rays, surface


def intrinsics_for(size: tuple[int, int], hfov_deg: float) -> np.ndarray:
    """``[fx, fy, cx, cy]`` of a square-pixel camera with the given horizontal field of view."""
    h, w = size
    f = 0.5 * w / np.tan(np.radians(hfov_deg) / 2)
    return np.array([f, f, (w - 1) / 2.0, (h - 1) / 2.0], np.float64)


@dataclass
class RenderedClip:
    """All frames of a clip in temporal order, with dense ground truth for each.

    Attributes:
        images: ``[T, H, W, 3]`` float32 in [0, 255] (integer values, as an 8-bit camera gives).
        depth: ``[T, H, W]`` float32 z-depth in metres, 0 for sky.
        instance: ``[T, H, W]`` int32, car track id + 1, 0 elsewhere (Virtual KITTI 2's convention).
        semantic: ``[T, H, W]`` uint8 index into :data:`~.textures.CLASSES`.
        glass: ``[T, H, W]`` bool, windows of buildings and cars.
        dynamic: ``[T, H, W]`` bool, pixels of moving cars.
        below_horizon: ``[T, H, W]`` bool, rays pointing below the horizontal.
        lidar: frame index -> ``[H, W]`` float32 simulated lidar depth (0 = no return).
        poses: ``[T, 4, 4]`` float64 world-to-camera.
        intrinsics: ``[4]`` float64.
        key: temporal index of the keyframe.
        tracks: the cars.
        boxes2d: ``[T, n_tracks, 4]`` (left, right, top, bottom) of each car's projected 3D box,
            unclipped, NaN where any corner is behind the camera.
    """

    images: np.ndarray
    depth: np.ndarray
    instance: np.ndarray
    semantic: np.ndarray
    glass: np.ndarray
    dynamic: np.ndarray
    below_horizon: np.ndarray
    poses: np.ndarray
    intrinsics: np.ndarray
    key: int
    tracks: list[Track]
    boxes2d: np.ndarray
    lidar: dict[int, np.ndarray] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return self.images.shape[0]

    def order(self) -> list[int]:
        """Temporal indices with the keyframe first, then the others in time order."""
        return [self.key] + [t for t in range(self.num_frames) if t != self.key]


def _sky(light, dx, dy, dz, clouds: bool = True) -> np.ndarray:
    n = np.sqrt(dx * dx + dy * dy + dz * dz)
    ux, uy, uz = dx / n, dy / n, dz / n
    up = np.sqrt(np.clip(uz, 0.0, 1.0))[:, None]
    col = light.sky_horizon[None, :] * (1 - up) + light.sky_zenith[None, :] * up
    sun = np.clip(ux * light.sun[0] + uy * light.sun[1] + uz * light.sun[2], 0.0, 1.0)
    col = col + light.sun_colour[None, :] * (0.25 * sun**24)[:, None]
    if clouds and light.clouds > 0:
        # Clouds on a layer 1 km up: far enough to look the same from every frame of a clip.
        k = 1000.0 / np.maximum(uz, 0.03)
        cx, cy = ux * k, uy * k
        fp = k * 1.5e-3 / np.maximum(uz, 0.03)
        c = fbm2(cx.astype(np.float32), cy.astype(np.float32), fp.astype(np.float32), 900.0, 4,
                 offset=light.cloud_offset)
        cover = np.clip((c + light.clouds - 0.55) * 3.0, 0.0, 1.0)[:, None]
        cloud_col = np.array([0.92, 0.92, 0.94]) * (0.75 + 0.5 * c[:, None])
        col = col * (1 - cover) + cloud_col * cover
    return col.astype(np.float32)


def cast_pixels(scene: Scene, pose: np.ndarray, tau: float, intrinsics, size: tuple[int, int]):
    """Cast a camera's pixel rays into ``scene`` at frame ``tau``.

    Returns:
        ``(grid, t [H, W], ids [H, W], hit, P, rays)``: the :class:`PixelGrid`, the z-depth and
        primitive of every pixel, the flat indices of the pixels that hit something (not sky), their
        world points ``[n, 3]`` and their :class:`Rays` (for texture footprints).
    """
    h, w = size
    grid = PixelGrid(pose, intrinsics, h, w)
    t, ids = cast(grid, scene, tau)
    hit = np.flatnonzero(ids.reshape(-1) != SKY_ID)
    d = np.stack([grid.dx.reshape(-1)[hit], grid.dy.reshape(-1)[hit], grid.dz.reshape(-1)[hit]], 1)
    tt = t.reshape(-1)[hit]
    P = grid.origin[None, :] + tt[:, None].astype(np.float64) * d
    fx, fy = float(intrinsics[0]), float(intrinsics[1])
    r_wc = pose[:3, :3].T
    rays = Rays(d, tt, (r_wc[:, 0] / fx).astype(np.float32), (r_wc[:, 1] / fy).astype(np.float32))
    return grid, t, ids, hit, P, rays


def render_frame(scene: Scene, pose: np.ndarray, tau: float, intrinsics, size: tuple[int, int]) -> dict:
    """Linear radiance and ground truth of one frame.

    Returns:
        dict with ``radiance [H, W, 3]``, ``depth``, ``ids`` (primitive per pixel), ``glass``,
        ``semantic``, ``below_horizon`` (all ``[H, W]``).
    """
    h, w = size
    grid, t, ids, hit, P, rays = cast_pixels(scene, pose, tau, intrinsics, size)
    light = scene.light
    flat_ids = ids.reshape(-1)
    d, tt = rays.d, rays.t
    surf = surface(scene, flat_ids[hit], P, tau, rays)

    n = surf.normal
    lambert = np.clip(n @ light.sun.astype(np.float32), 0.0, 1.0)
    sky_light = (0.75 + 0.25 * n[:, 2])[:, None]
    ambient = light.ambient[None, :].astype(np.float32) * sky_light
    direct = light.sun_colour[None, :].astype(np.float32) * lambert[:, None]
    direct *= (1.0 - 0.92 * building_shadow(scene, P))[:, None]
    ground = np.flatnonzero(flat_ids[hit] < -1)
    if len(ground) and scene.tracks:
        ao, shadow = car_shadows(scene, P[ground], tau)
        ambient[ground] *= (1.0 - 0.6 * ao)[:, None]
        direct[ground] *= (1.0 - 0.85 * shadow)[:, None]
    radiance = surf.albedo * (ambient + direct)
    if surf.glass.any():
        # Glass: a dim interior plus a faint, smooth reflection of the sky (Schlick's Fresnel term).
        g = np.flatnonzero(surf.glass)
        view = d[g] / np.linalg.norm(d[g], axis=1, keepdims=True)
        ng = n[g]
        cos = np.abs((view * ng).sum(1))
        fres = 0.04 + 0.5 * (1.0 - cos) ** 5
        refl = view - 2 * (view * ng).sum(1, keepdims=True) * ng
        sky = _sky(light, refl[:, 0], refl[:, 1], np.abs(refl[:, 2]), clouds=False)
        radiance[g] += fres[:, None] * sky * 0.8

    out = np.empty((h * w, 3), np.float32)
    sky_px = np.flatnonzero(flat_ids == SKY_ID)
    out[hit] = radiance
    if len(sky_px):
        out[sky_px] = _sky(light, grid.dx.reshape(-1)[sky_px], grid.dy.reshape(-1)[sky_px], grid.dz.reshape(-1)[sky_px])
    depth = np.zeros(h * w, np.float32)
    depth[hit] = tt
    glass = np.zeros(h * w, bool)
    glass[hit] = surf.glass
    semantic = np.full(h * w, CLASS_ID["Sky"], np.uint8)
    semantic[hit] = surf.klass
    return {
        "radiance": out.reshape(h, w, 3), "depth": depth.reshape(h, w), "ids": ids,
        "glass": glass.reshape(h, w), "semantic": semantic.reshape(h, w), "below_horizon": grid.dz < 0,
    }


def _expose(radiance: np.ndarray, light, rng: np.random.Generator) -> np.ndarray:
    """Camera response: exposure, white balance, gamma, a slight optical blur, noise, 8 bits."""
    img = np.clip(radiance * (light.exposure * light.gain).astype(np.float32), 0.0, 1.0) ** (1 / 2.2) * 255.0
    k = np.float32(0.15)
    img[:, 1:-1] = (1 - 2 * k) * img[:, 1:-1] + k * (img[:, :-2] + img[:, 2:])
    img[1:-1] = (1 - 2 * k) * img[1:-1] + k * (img[:-2] + img[2:])
    img = img + np.float32(light.noise) * rng.standard_normal(img.shape, dtype=np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.float32)


def _boxes2d(scene: Scene, pose: np.ndarray, intrinsics, tau: float) -> np.ndarray:
    out = np.full((len(scene.tracks), 4), np.nan)
    if not scene.tracks:
        return out
    corners = primitive_corners(scene, tau)
    fx, fy, cx, cy = intrinsics
    for i, track in enumerate(scene.tracks):
        pts = corners[track.primitives].reshape(-1, 3)
        pc = pts @ pose[:3, :3].T + pose[:3, 3]
        if (pc[:, 2] <= 0.1).any():
            continue
        u, v = fx * pc[:, 0] / pc[:, 2] + cx, fy * pc[:, 1] / pc[:, 2] + cy
        out[i] = (u.min(), u.max(), v.min(), v.max())
    return out


def render_clip(scene: Scene, size: tuple[int, int], rng: np.random.Generator,
                lidar_frames: tuple[int, ...] | None = None, lidar_seed: tuple[int, ...] | None = None,
                poses: np.ndarray | None = None) -> RenderedClip:
    """Render every frame of ``scene`` at ``size = (H, W)``.

    Args:
        scene: from :func:`~.scene_sampling.sample_scene`.
        size: ``(H, W)``.
        rng: sensor noise.
        lidar_frames: temporal indices that get a simulated lidar scan (default: the keyframe).
        lidar_seed: entropy of the lidar's random drops; frame ``t`` uses ``default_rng([*lidar_seed, t])``,
            so a frame's scan does not depend on which other frames are scanned (default: ``rng``).
        poses: ``[T, 4, 4]`` cameras to render instead of the scene's (e.g. a stereo partner).
    """
    h, w = size
    if h < 2 or w < 2:
        raise ValueError(f"size: expected (H, W) of at least 2 x 2, got {size}")
    poses = scene.poses if poses is None else poses
    K = intrinsics_for(size, scene.hfov_deg)
    T = len(poses)
    images = np.empty((T, h, w, 3), np.float32)
    depth = np.empty((T, h, w), np.float32)
    instance = np.zeros((T, h, w), np.int32)
    semantic = np.empty((T, h, w), np.uint8)
    glass = np.empty((T, h, w), bool)
    dynamic = np.zeros((T, h, w), bool)
    below = np.empty((T, h, w), bool)
    moving_prim = np.zeros(scene.num_primitives + 1, bool)
    track_of = np.full(scene.num_primitives + 1, -1, np.int32)
    for track in scene.tracks:
        track_of[track.primitives] = track.track_id
        moving_prim[track.primitives] = track.moving
    boxes = np.full((T, len(scene.tracks), 4), np.nan)
    lidar = {}
    frames = {}
    for i in range(T):
        tau = float(scene.times[i])
        fr = render_frame(scene, poses[i], tau, K, size)
        frames[i] = fr
        images[i] = _expose(fr["radiance"], scene.light, rng)
        depth[i], glass[i], semantic[i], below[i] = fr["depth"], fr["glass"], fr["semantic"], fr["below_horizon"]
        ids = fr["ids"]
        safe = np.where(ids >= 0, ids, scene.num_primitives)
        instance[i] = track_of[safe] + 1
        dynamic[i] = moving_prim[safe]
        boxes[i] = _boxes2d(scene, poses[i], K, tau)
    for i in (scene.key,) if lidar_frames is None else lidar_frames:
        drops = rng if lidar_seed is None else np.random.default_rng([*lidar_seed, i])
        lidar[i] = simulate_lidar(scene, poses[i], float(scene.times[i]), K, depth[i], glass[i], drops)
    return RenderedClip(images=images, depth=depth, instance=instance, semantic=semantic, glass=glass,
                        dynamic=dynamic, below_horizon=below, poses=poses.copy(), intrinsics=K, key=scene.key,
                        tracks=scene.tracks, boxes2d=boxes, lidar=lidar)
