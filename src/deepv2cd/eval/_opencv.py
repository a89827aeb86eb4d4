"""OpenCV, imported where it is needed, and frames as the grey images it reads."""

from __future__ import annotations

import numpy as np
import torch


def need_cv2():
    """The cv2 module, or one clear error naming the package to install."""
    try:
        import cv2
    except ImportError:
        raise ImportError("classical poses need OpenCV: pip install opencv-python-headless") from None
    return cv2


def grey_uint8(image) -> np.ndarray:
    """``[3, H, W]`` tensor in [0, 255] or ``[H, W, 3]`` / ``[H, W]`` uint8 array -> ``[H, W]`` uint8."""
    a = image.detach().cpu().numpy() if isinstance(image, torch.Tensor) else np.asarray(image)
    if a.ndim == 3 and a.shape[0] == 3 and a.shape[-1] != 3:
        a = a.transpose(1, 2, 0)
    if a.ndim == 3:
        if a.shape[-1] != 3:
            raise ValueError(f"image: expected [3, H, W], [H, W, 3] or [H, W], got shape {list(a.shape)}")
        a = a.astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    elif a.ndim != 2:
        raise ValueError(f"image: expected [3, H, W], [H, W, 3] or [H, W], got shape {list(a.shape)}")
    return np.clip(np.rint(a), 0, 255).astype(np.uint8)
