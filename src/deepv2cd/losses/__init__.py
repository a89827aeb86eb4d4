"""Training losses (DESIGN.md section 5.1, the paper's "Losses" section), one function each.

Depth-like arguments are in the networks' internal unit (``metres * depth_scale``) unless a
docstring says otherwise, so that the paper's constants keep their meaning. Every loss returns a
scalar tensor and is finite when its mask is empty (it is then zero).
"""

from .depth import (
    depth_focal_loss,
    depth_l1,
    edge_aware_smoothness,
    fill_depth,
    masked_mean,
    smoothness,
    target_distribution,
)
from .motion import MAX_FLOW_ERROR, confidence_regularizer, flow_loss, residual_loss, se3_loss, target_loss
from .objectives import (
    LossWeights,
    depth_supervised_loss,
    motion_supervised_loss,
    semi_supervised_loss,
    sequence_loss,
    sequence_weights,
)
from .photometric import photometric_error, photometric_loss

__all__ = [
    "MAX_FLOW_ERROR", "LossWeights", "confidence_regularizer", "depth_focal_loss", "depth_l1",
    "depth_supervised_loss", "edge_aware_smoothness", "fill_depth", "flow_loss", "masked_mean",
    "motion_supervised_loss", "photometric_error", "photometric_loss", "residual_loss", "se3_loss",
    "semi_supervised_loss", "sequence_loss", "sequence_weights", "smoothness", "target_distribution",
    "target_loss",
]
