"""What a metrics file says about the model that made it."""

from __future__ import annotations

import dataclasses
from typing import Any

import torch


def model_description(model, checkpoint: str | None = None) -> dict:
    """JSON-ready facts about the model: class, name (DeepV2cD / DeepV2D), config, parameters."""
    config = getattr(model, "config", None)
    if config is not None and hasattr(config, "to_dict"):
        cfg = config.to_dict()
    elif config is not None and dataclasses.is_dataclass(config):
        cfg = dataclasses.asdict(config)
    else:
        cfg = dict(vars(config)) if config is not None else {}
    head = cfg.get("uncertainty_head", True)
    info: dict[str, Any] = {
        "class": type(model).__name__,
        "name": "DeepV2cD" if head else "DeepV2D",
        "checkpoint": checkpoint,
        "config": cfg,
    }
    if isinstance(model, torch.nn.Module):
        info["parameters"] = int(sum(p.numel() for p in model.parameters()))
    return info
