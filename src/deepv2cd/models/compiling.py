"""Optional ``torch.compile`` of the model's convolutional parts."""

from __future__ import annotations

from torch import nn


def compile_networks(model: nn.Module, dynamic: bool | None = False) -> nn.Module:
    """``torch.compile`` the convolutional parts of a :class:`DeepV2cD` in place (eager is the default).

    Compiled: the image encoders, the residual-flow U-Net, the 3D hourglasses and the depth and
    uncertainty heads, i.e. the layers whose memory-bound batch norm, ReLU and sums the compiler
    fuses. The geometry, the cost volume and the Gauss-Newton solve stay eager. The parameters,
    checkpoints and outputs (to rounding) are unchanged; the first call of each input size
    compiles (seconds to minutes), later calls reuse it.

    Returns:
        ``model``.

    Raises:
        RuntimeError: this torch build cannot compile (e.g. no C++ compiler for the CPU backend),
            raised at the first call.
    """
    parts = [model.motion.encoder, model.motion.flownet, model.depth.encoder, *model.depth.hourglasses,
             *model.depth.heads]
    if model.depth.uncertainty is not None:
        parts.append(model.depth.uncertainty)
    for part in parts:
        part.compile(dynamic=dynamic)
    return model
