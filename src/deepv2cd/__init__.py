"""DeepV2cD: camera poses, dense keyframe depth and a learned per-pixel uncertainty from a short
monocular video clip (PyTorch).

    >>> import deepv2cd as dv
    >>> model = dv.DeepV2cD.from_pretrained("weights/deepv2cd-driving")   # doctest: +SKIP
    >>> pred = model.predict(images, intrinsics)                                   # doctest: +SKIP
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

from . import data, geometry  # noqa: E402

# The model and evaluation modules are imported on first use, which keeps `deepv2cd --help` fast.
_LAZY = {
    "ModelConfig": ("deepv2cd.models", "ModelConfig"),
    "DeepV2cD": ("deepv2cd.models", "DeepV2cD"),
    "Prediction": ("deepv2cd.models", "Prediction"),
    "eval": ("deepv2cd.eval", None),
    "models": ("deepv2cd.models", None),
}


def __getattr__(name: str):
    if name in _LAZY:
        module_name, attr = _LAZY[name]
        module = importlib.import_module(module_name)
        return module if attr is None else getattr(module, attr)
    raise AttributeError(f"module 'deepv2cd' has no attribute {name!r}")


__all__ = ["__version__", "data", "geometry", "ModelConfig", "DeepV2cD", "Prediction", "eval", "models"]
