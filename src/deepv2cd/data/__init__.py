"""Data: the ``Clip`` type, the SynthDrive procedural data set and the real data-set loaders."""

from .clip import Clip, collate
from .folder import ImageFolder as ImageFolder  # re-exported
from .synthdrive import SynthDrive as SynthDrive  # re-exported

__all__ = ["Clip", "collate"]
