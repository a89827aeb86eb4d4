"""An exponential moving average of the weights, the one a stage validates and ends with.

Fine-tuning at a constant rate on a small real set moves the weights around a good region rather
than into it: consecutive runs of the same stage end 0.01-0.02 apart in abs rel on the same
frames. The average of the weights over the last few hundred steps sits nearer the middle of
that region (Polyak averaging; the "EMA" weights of many detection and depth recipes).
"""

from __future__ import annotations

import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

PREFIX = "average."


class WeightAverage:
    """``A_1 = W_1``, ``A_t = decay * A_{t-1} + (1 - decay) * W_t`` over the weights and buffers.

    A thin layer over torch's :class:`~torch.optim.swa_utils.AveragedModel`: the batch-norm running
    statistics are averaged with the weights (``use_buffers``), so the average is a model that
    runs as it is, without a pass to re-estimate them.

    Args:
        model: the model being trained (copied; the copy holds the average).
        decay: weight of the previous average, in (0, 1); ``1 / (1 - decay)`` steps is the window.

    Example:
        >>> net = torch.nn.Linear(1, 1, bias=False)
        >>> avg = WeightAverage(net, decay=0.5)
        >>> for w in (2.0, 4.0):
        ...     _ = net.weight.data.fill_(w)
        ...     avg.update(net)
        >>> float(avg.module.weight)  # 0.5 * 2 + 0.5 * 4
        3.0
    """

    def __init__(self, model: torch.nn.Module, decay: float):
        if not 0.0 < decay < 1.0:
            raise ValueError(f"ema_decay: expected a value in (0, 1), got {decay}")
        self._averaged = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)
        self._averaged.requires_grad_(False)

    @property
    def module(self) -> torch.nn.Module:
        """The averaged model (a copy of the trained model's class)."""
        return self._averaged.module

    @property
    def updates(self) -> int:
        """How many weight sets the average holds (0 before the first :meth:`update`)."""
        return int(self._averaged.n_averaged)

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        """Fold the current weights of ``model`` into the average (the first call copies them)."""
        self._averaged.update_parameters(model)

    @torch.no_grad()
    def copy_to(self, model: torch.nn.Module) -> None:
        """Give ``model`` the averaged weights and buffers (a no-op before the first update)."""
        if self.updates:
            model.load_state_dict(self.module.state_dict())

    def state_tensors(self) -> dict[str, torch.Tensor]:
        """The average as tensors for a training checkpoint (keys start with ``average.``)."""
        return {PREFIX + k: v.detach().cpu().contiguous() for k, v in self._averaged.state_dict().items()}

    def load_state_tensors(self, tensors: dict[str, torch.Tensor]) -> bool:
        """Restore what :meth:`state_tensors` wrote; False (and no change) if ``tensors`` hold none."""
        state = {k[len(PREFIX):]: v for k, v in tensors.items() if k.startswith(PREFIX)}
        if not state:
            return False
        self._averaged.load_state_dict(state)
        return True
