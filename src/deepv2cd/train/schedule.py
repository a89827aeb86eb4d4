"""The stage schedules DeepV2D trains with: learning-rate steps and the motion batch norm's mode.

- learning rates: ``lr_decay`` every ``lr_decay_every`` steps (DeepV2D's stage 1: x0.5 every 5000),
  or once after ``lr_decay_at`` of the stage (stage 2: x0.2 at 80 %);
- the motion encoder's batch norm: trained (batch statistics) in stage 1, frozen (running
  statistics, parameters left out of the optimiser) in stage 2, DeepV2D's ``bn_is_training``;
- an uncertainty stage: everything frozen but the uncertainty head.
"""

from __future__ import annotations

import torch

from .config import StageConfig


def learning_rate_factor(stage: StageConfig, step_in_stage: int) -> float:
    """The stage's step schedule: ``lr_decay^(t // lr_decay_every)``, or ``lr_decay`` after ``lr_decay_at``.

    Example:
        >>> from deepv2cd.train.config import StageConfig
        >>> [learning_rate_factor(StageConfig(lr_decay=0.5, lr_decay_every=5000), t) for t in (0, 4999, 5000, 10000)]
        [1.0, 1.0, 0.5, 0.25]
        >>> [learning_rate_factor(StageConfig(steps=100), t) for t in (79, 80)]
        [1.0, 0.2]
    """
    if stage.lr_decay_every > 0:
        return stage.lr_decay ** (step_in_stage // stage.lr_decay_every)
    return stage.lr_decay if step_in_stage >= stage.lr_decay_at * stage.steps else 1.0


def _norms(module: torch.nn.Module):
    from ..models.layers import ShiftBatchNorm

    return [m for m in module.modules() if isinstance(m, (torch.nn.modules.batchnorm._BatchNorm, ShiftBatchNorm))]


def motion_norm_parameters(motion: torch.nn.Module) -> list[torch.nn.Parameter]:
    """The batch-norm parameters of the motion network (its encoder's shifts or scales and shifts)."""
    return [p for m in _norms(motion) for p in m.parameters(recurse=False)]


def set_motion_norm_mode(motion: torch.nn.Module, frozen: bool) -> None:
    """Frozen: the motion network's batch norms use their running statistics (eval mode) while the
    rest of the model trains (DeepV2D's ``bn_is_training=False`` after stage 1); else they follow
    the module's mode."""
    for m in _norms(motion):
        m.train(motion.training and not frozen)


def set_stage_mode(model: torch.nn.Module, stage: StageConfig) -> None:
    """Put a model in train mode the way ``stage`` trains it: which modules normalise with batch
    statistics and which parameters get gradients.

    - ``motion`` and ``joint`` stages: every parameter trainable, the motion encoder's batch norm
      as ``stage.motion_bn_frozen`` says (:func:`set_motion_norm_mode`);
    - ``uncertainty`` stages: both networks in eval mode (running statistics, so that the volume
      the head learns from is the one inference gives it) and without gradients, except the
      uncertainty head, which trains (its own batch norm included).

    Example:
        >>> from deepv2cd.models import DeepV2cD, ModelConfig
        >>> from deepv2cd.train.config import StageConfig
        >>> m = DeepV2cD(ModelConfig.preset("cpu"))
        >>> set_stage_mode(m, StageConfig(kind="uncertainty"))
        >>> m.depth.training, m.depth.uncertainty.training, m.depth.encoder.training
        (False, True, False)
        >>> sum(p.requires_grad for p in m.parameters()) == len(list(m.depth.uncertainty.parameters()))
        True
    """
    if stage.kind == "uncertainty":
        model.eval()
        for p in model.parameters():
            p.requires_grad_(False)
        head = model.depth.uncertainty
        head.train()
        for p in head.parameters():
            p.requires_grad_(True)
        return
    model.train()
    for p in model.parameters():
        p.requires_grad_(True)
    set_motion_norm_mode(model.motion, frozen=stage.motion_bn_frozen)
