"""Numeric precision of the networks: ``"auto"``, ``"fp32"`` or ``"bf16"``.

bf16 runs the convolutions on the matrix units (AMX or AVX512-BF16 on x86 CPUs, tensor cores on
CUDA GPUs of compute capability >= 8.0) through ``torch.autocast``; ``auto`` picks it where the
hardware has it and fp32 elsewhere. The numerically sensitive parts stay in fp32 or fp64 whatever
the choice, each with its reason beside the code: the Gauss-Newton normal equations and their
solve (fp64), softmax, soft-argmax and entropy over the depth hypotheses, sigma, and every loss.
"""

from __future__ import annotations

import contextlib
import functools
import warnings

import torch

PRECISIONS = ("auto", "fp32", "bf16")


@functools.cache
def _cpu_flags() -> frozenset[str]:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    return frozenset()


def has_fast_bf16(device: torch.device | str = "cpu") -> bool:
    """Whether ``device`` runs bf16 convolutions natively (CPU: AMX-BF16 or AVX512-BF16; CUDA: >= sm80).

    Example:
        >>> isinstance(has_fast_bf16("cpu"), bool)
        True
    """
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.get_device_capability(device)[0] >= 8
    if device.type == "cpu":
        return bool({"amx_bf16", "avx512_bf16"} & _cpu_flags()) and torch.backends.mkldnn.is_available()
    return False


def resolve_precision(precision: str, device: torch.device | str = "cpu") -> str:
    """``"fp32"`` or ``"bf16"``: the precision ``precision`` means on ``device``.

    Raises:
        ValueError: ``precision`` is not one of ``"auto"``, ``"fp32"``, ``"bf16"``.

    Example:
        >>> resolve_precision("fp32", "cpu")
        'fp32'
        >>> resolve_precision("auto", "cpu") == ("bf16" if has_fast_bf16("cpu") else "fp32")
        True
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision: expected one of {', '.join(PRECISIONS)}, got {precision!r}")
    if precision == "auto":
        return "bf16" if has_fast_bf16(device) else "fp32"
    if precision == "bf16" and not has_fast_bf16(device):
        _warn_slow_bf16(str(torch.device(device)))
    return precision


@functools.cache  # once per device and process: resolve_precision runs in every forward
def _warn_slow_bf16(device: str) -> None:
    # Without the matrix units torch emulates bf16 convolutions: measured 30x slower than fp32 on an
    # AVX2-only CPU. It still gives bf16's results, so it is allowed, but nobody should wait unaware.
    warnings.warn(f"precision bf16: {device} has no fast bf16 (AMX or AVX512-BF16 on CPUs, compute "
                  "capability >= 8.0 on CUDA), so bf16 convolutions are emulated and many times slower "
                  "than fp32; use precision auto or fp32 here", RuntimeWarning, stacklevel=3)


def autocast(precision: str, device: torch.device | str = "cpu"):
    """The autocast context of a resolved precision (``"fp32"``: no autocast)."""
    device = torch.device(device)
    if precision == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def fast_layout_2d(x: torch.Tensor) -> torch.Tensor:
    """``[B, C, H, W]`` in channels-last under reduced-precision autocast (oneDNN's native layout:
    the image encoders run 2-3x faster in it), unchanged otherwise."""
    if torch.is_autocast_enabled(x.device.type):
        return x.contiguous(memory_format=torch.channels_last)
    return x
