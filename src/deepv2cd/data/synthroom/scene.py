"""A random room: walls, floor, ceiling, furniture and clutter, people, doors, lights, a hand-held path.

The world frame is right-handed with ``z`` up; the floor is ``z = 0`` and the room spans
``[-sx/2, sx/2] x [-sy/2, sy/2] x [0, sz]``. Time is counted in frames relative to the keyframe
(``tau = 0``); velocities are per frame of the clip. The geometry is SynthDrive's: yaw-rotated boxes
and spheres over a ground plane, ray cast by :mod:`deepv2cd.data.synthdrive.raycast`. What a room adds
is motion the street does not have: a door swings about its hinge, so a frame's geometry is the
snapshot :meth:`RoomScene.at` returns.

This module holds the types and the materials; :func:`~.sampling.sample_room` draws a room.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..synthdrive.scene import Scene

# --- materials ------------------------------------------------------------------------------------
(WALL, CEILING, WOOD, PAINTED, FABRIC, SCREEN, BOOK, PICTURE, WINDOW, DOOR, SKIN, CLOTH, RUG, PLANT, METAL,
 PLASTIC, LAMP, OPENING) = range(18)
MATERIAL_NAMES = ("wall", "ceiling", "wood", "painted", "fabric", "screen", "book", "picture", "window", "door",
                  "skin", "cloth", "rug", "plant", "metal", "plastic", "lamp", "opening")
# Light sources: their colour is radiance, not albedo.
EMISSIVE = (WINDOW, LAMP)
# Surfaces an active depth sensor mostly misses (glass, screens, polished metal).
SHINY = (WINDOW, SCREEN, METAL)

WALL_THICKNESS = 0.2  # metres; wall and ceiling boxes overlap at the corners by this much
MIN_DEPTH = 0.2  # metres: the indoor depth range of DeepV2D's NYU / ScanNet models
MAX_DEPTH = 10.0
HFOV_RANGE = (54.0, 68.0)  # degrees: ScanNet (58), NYU and TUM (62-64) lie inside
MOTIONS = ("walk", "sideways", "backward", "rotate", "still", "free")


def check_motion(motion: str | None) -> None:
    """Refuse a camera motion that is not one of :data:`MOTIONS` (None: the standing mix)."""
    if motion is not None and motion not in MOTIONS:
        raise ValueError(f"motion: expected one of {', '.join(MOTIONS)} or None, got {motion!r}")


@dataclass
class Door:
    """A door panel swinging about a vertical hinge: at frame ``tau`` its yaw is ``yaw0 + rate tau``."""

    prim: int
    hinge: np.ndarray  # [2] world x, y of the hinge axis
    arm: float  # hinge to panel centre, along the panel (m)
    yaw0: float
    rate: float  # radians per frame

    def pose_at(self, tau: float) -> tuple[np.ndarray, float]:
        yaw = self.yaw0 + self.rate * tau
        return self.hinge + self.arm * np.array([np.cos(yaw), np.sin(yaw)]), yaw


@dataclass
class RoomLight:
    """Lighting and camera response of a clip (the fields SynthDrive's exposure reads, plus lamps)."""

    lamps: np.ndarray  # [L, 3] positions of point lights (world)
    lamp_colour: np.ndarray  # [L, 3] intensity per channel (radiance at 1 m)
    ambient: np.ndarray  # [3]
    window_dir: np.ndarray  # [3] unit direction the daylight travels (zero: no daylight)
    window_colour: np.ndarray  # [3]
    brightness: float  # mean linear brightness of the exposed keyframe (auto-exposure's target)
    gain: np.ndarray  # [3] white balance
    noise: float  # sensor noise std in 8-bit levels


@dataclass
class RoomScene:
    """Everything a room clip is rendered from.

    Attributes:
        geometry: the primitives at the keyframe (walkers move with ``geometry.velocity``).
        doors: the swinging doors (their ``geometry.center``/``yaw`` are overridden per frame).
        moving: ``[P]`` bool, primitives that move during the clip (walkers, swinging doors).
        floor: ``[8]`` floor parameters (style, colours, scale, phase).
        light: lights and camera response.
        extent: ``(sx, sy, sz)`` the room's inner size in metres.
        poses: ``[T, 4, 4]`` world-to-camera in temporal order; ``times`` their ``tau``; ``key``.
        motion: which kind of hand-held motion the camera makes (one of :data:`MOTIONS`).
        hfov_deg: horizontal field of view.
    """

    geometry: Scene
    doors: list[Door]
    moving: np.ndarray
    floor: np.ndarray
    light: RoomLight
    extent: tuple[float, float, float]
    poses: np.ndarray
    times: np.ndarray
    key: int
    motion: str
    hfov_deg: float
    walls: list[int] = field(default_factory=list)  # primitive indices of the four walls

    @property
    def num_primitives(self) -> int:
        return self.geometry.num_primitives

    def at(self, tau: float) -> Scene:
        """The geometry at frame ``tau``, as a static :class:`Scene` (every primitive where it is then)."""
        g = self.geometry
        center = g.center + tau * g.velocity
        yaw = g.yaw.copy()
        for d in self.doors:
            xy, yaw[d.prim] = d.pose_at(tau)
            center[d.prim, :2] = xy
        return Scene(kind=g.kind, material=g.material, center=center, half=g.half, yaw=yaw,
                     velocity=np.zeros_like(g.velocity), track=g.track, params=g.params, tracks=[], road=None,
                     light=None, poses=self.poses, times=self.times, key=self.key, hfov_deg=self.hfov_deg)
