"""Training: the two-stage procedure, resumable runs, ``torchrun`` distribution, prediction cache."""

from .config import AugmentConfig, StageConfig, TrainConfig, load_config
from .trainer import Trainer

__all__ = ["AugmentConfig", "StageConfig", "TrainConfig", "Trainer", "load_config"]
