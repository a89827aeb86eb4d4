"""The DeepV2cD networks: motion network, depth network with the uncertainty head, coupled inference.

    >>> from deepv2cd.models import DeepV2cD, ModelConfig
    >>> model = DeepV2cD(ModelConfig.preset("cpu"))
"""

from .config import ModelConfig
from .deepv2cd import DeepV2cD
from .depth import DepthNetwork
from .heads import depth_hypotheses, entropy, sigma_from_confidence, soft_argmax
from .motion import MotionNetwork
from .outputs import DepthOutput, ModelOutput, MotionOutput, Prediction, scale_translation

__all__ = [
    "ModelConfig", "DeepV2cD", "Prediction", "ModelOutput", "MotionOutput", "DepthOutput",
    "DepthNetwork", "MotionNetwork", "soft_argmax", "entropy", "depth_hypotheses", "sigma_from_confidence",
    "scale_translation",
]
