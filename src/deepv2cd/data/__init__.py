"""Data: the ``Clip`` type, the SynthDrive procedural data set and the real data-set loaders."""

from .clip import Clip, collate

__all__ = ["Clip", "collate"]
