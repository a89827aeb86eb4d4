"""SynthRoom: procedural hand-held indoor clips with dense depth, an RGB-D sensor model and movers.

It shares SynthDrive's ray caster, noise and exposure. Modules: :mod:`.scene` (types, materials),
:mod:`.sampling` (rooms and what is in them), :mod:`.furniture` (items in their own frame),
:mod:`.camera` (hand-held paths), :mod:`.shading` (textures and light),
:mod:`.render` (frames and ground truth), :mod:`.sensor` (the RGB-D depth) and :mod:`.dataset`.
"""

from .dataset import (
    DEFAULT_SIZE,
    SPLITS,
    TEST_CLIPS,
    TEST_SEED,
    TRAIN_CLIPS,
    TRAIN_SEED,
    VAL_CLIPS,
    VAL_SEED,
    SynthRoom,
    rendered_room_to_clip,
)
from .render import RenderedRoom, render_room
from .sampling import sample_room
from .scene import MAX_DEPTH, MIN_DEPTH, MOTIONS, RoomScene
from .sensor import simulate_rgbd

__all__ = [
    "SynthRoom", "rendered_room_to_clip", "RenderedRoom", "render_room", "sample_room", "RoomScene", "simulate_rgbd",
    "MOTIONS", "MIN_DEPTH", "MAX_DEPTH", "DEFAULT_SIZE", "SPLITS", "TEST_CLIPS", "TEST_SEED", "TRAIN_CLIPS",
    "TRAIN_SEED", "VAL_CLIPS", "VAL_SEED",
]
