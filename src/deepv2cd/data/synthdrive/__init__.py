"""SynthDrive: procedural dynamic driving scenes with dense depth, moving-object masks and a lidar.

Modules: :mod:`.scene` (what is in a street), :mod:`.raycast` (intersections), :mod:`.noise` and
:mod:`.textures` (appearance), :mod:`.render` (frames and ground truth), :mod:`.lidar` (the sparse
scan) and :mod:`.dataset` (the ``torch`` Dataset and its standing splits).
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
    SynthDrive,
    rendered_to_clip,
)
from .render import RenderedClip, intrinsics_for, render_clip
from .scene import Scene
from .scene_sampling import sample_scene

__all__ = [
    "SynthDrive", "rendered_to_clip", "RenderedClip", "render_clip", "intrinsics_for", "Scene", "sample_scene",
    "DEFAULT_SIZE", "SPLITS", "TEST_CLIPS", "TEST_SEED", "TRAIN_CLIPS", "TRAIN_SEED", "VAL_CLIPS", "VAL_SEED",
]
