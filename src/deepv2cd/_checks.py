"""Input checks shared by the public entry points.

Every public function validates its arguments here so that a user sees one clear ``ValueError``
naming the argument, the expected shape and the actual one, instead of a traceback from inside
``torch``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch


def _fmt(expected: Sequence[int | str | None]) -> str:
    return "[" + ", ".join("*" if e is None else str(e) for e in expected) + "]"


def check_shape(name: str, tensor: object, expected: Sequence[int | str | None]) -> None:
    """Raise ``ValueError`` unless ``tensor`` is a tensor whose shape matches ``expected``.

    ``expected`` holds ints (exact sizes), strings (symbolic sizes, any value: "B", "H", ...) or
    ``None`` (any value). One ``"..."`` admits any number of dimensions at its place.
    """
    if not isinstance(tensor, torch.Tensor):
        raise ValueError(f"{name}: expected a torch.Tensor of shape {_fmt(expected)}, got {type(tensor).__name__}")
    shape = tuple(tensor.shape)
    exp = list(expected)

    def match(dims, pattern):
        return len(dims) == len(pattern) and all(
            isinstance(e, str) or e is None or d == e for d, e in zip(dims, pattern)
        )

    if "..." in exp:
        k = exp.index("...")
        head, tail = exp[:k], exp[k + 1:]
        ok = len(shape) >= len(head) + len(tail) and match(shape[: len(head)], head) and match(
            shape[len(shape) - len(tail):], tail
        )
    else:
        ok = match(shape, exp)
    if not ok:
        raise ValueError(f"{name}: expected shape {_fmt(expected)}, got {list(shape)}")


def check_same(name_a: str, a: int, name_b: str, b: int) -> None:
    """Raise ``ValueError`` when two sizes that must agree differ."""
    if a != b:
        raise ValueError(f"{name_a} ({a}) and {name_b} ({b}) must be equal")


def check_intrinsics(name: str, intrinsics: torch.Tensor) -> None:
    """Intrinsics are ``[..., 4]`` = ``[fx, fy, cx, cy]`` with finite, positive focal lengths."""
    check_shape(name, intrinsics, ["...", 4])
    if intrinsics.numel() <= 64:
        # a few rows (every geometry call): one copy to the host and Python comparisons cost a
        # fifth of four tensor reductions
        rows = intrinsics.detach().reshape(-1, 4).tolist()
        finite = all(math.isfinite(v) for row in rows for v in row)
        positive = all(row[0] > 0 and row[1] > 0 for row in rows)
    else:
        finite = bool(torch.isfinite(intrinsics).all())
        positive = bool((intrinsics[..., :2] > 0).all())
    if not finite:
        raise ValueError(f"{name}: intrinsics must be finite, got {intrinsics.tolist()}")
    if not positive:
        raise ValueError(
            f"{name}: singular intrinsics, fx and fy must be positive, got {intrinsics[..., :2].tolist()}"
        )
