"""Building blocks: pre-activation convolutions, residual blocks, 2D and 3D hourglasses.

DeepV2D's convolutions are pre-activation (normalise, ReLU, then convolve), and its hourglasses
(Newell et al. 2016) add ``expand`` channels at every level:

    out = up(conv(inner(conv(pool(x'))))) + x',    x' = x + conv(conv(x))

with 2x2(x2) max pooling and nearest-neighbour 2x upsampling. Layers work on ``[B, C, H, W]`` (2D)
or ``[B, C, D, H, W]`` (3D) tensors; odd sizes are handled by ceil-mode pooling and cropping the
upsampled map to the skip connection's size.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class ShiftBatchNorm(nn.Module):
    """Batch norm with a learned shift and no scale: ``(x - mean) / sqrt(var + eps) + beta``.

    TF-slim's ``batch_norm`` default (``center=True, scale=False``), which DeepV2D's motion encoder
    uses: ``channels`` parameters instead of ``2 * channels``.

    Example:
        >>> bn = ShiftBatchNorm(4, dims=2).train()
        >>> y = bn(torch.randn(8, 4, 5, 5) * 3 + 2)
        >>> bool(y.mean((0, 2, 3)).abs().max() < 1e-5), sum(p.numel() for p in bn.parameters())
        (True, 4)
    """

    def __init__(self, channels: int, dims: int = 2, eps: float = 1e-5, momentum: float = 0.1) -> None:
        super().__init__()
        cls = nn.BatchNorm2d if dims == 2 else nn.BatchNorm3d
        self.norm = cls(channels, eps=eps, momentum=momentum, affine=False)
        self.bias = nn.Parameter(torch.zeros(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = (1, -1) + (1,) * (x.dim() - 2)
        return self.norm(x) + self.bias.view(shape)


def norm_layer(kind: str, channels: int, dims: int, momentum: float = 0.1) -> nn.Module:
    """A normalisation layer for ``dims``-D feature maps: ``"batch"`` (scale and shift),
    ``"batch-shift"`` (shift only, TF-slim's default), ``"group"`` or ``"none"``."""
    if kind == "batch":
        return (nn.BatchNorm2d if dims == 2 else nn.BatchNorm3d)(channels, eps=1e-5, momentum=momentum)
    if kind == "batch-shift":
        return ShiftBatchNorm(channels, dims, eps=1e-5, momentum=momentum)
    if kind == "group":
        groups = next(g for g in (8, 4, 2, 1) if channels % g == 0)
        return nn.GroupNorm(groups, channels)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"norm: expected 'batch', 'batch-shift', 'group' or 'none', got {kind!r}")


# PyTorch's CPU backend runs an fp32 3D convolution through oneDNN only when the batch is > 1 or
# B * C * D * H exceeds this; below it falls back to an im2col kernel that is 3-5x slower than the
# same convolution written as 2D convolutions over the D slices (measured on the cpu preset).
# bf16 and channels-last volumes always take oneDNN, which is then 3-7x faster than this path.
_ONEDNN_3D_MIN = 20480


def conv3d_as_2d(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    """A stride-1, 'same'-padded 3D convolution as a sum of 2D convolutions over the D taps.

    ``y[:, :, d] = sum_k conv2d(x[:, :, d + k - r], weight[:, :, k])`` with zero padding in D.
    Numerically the same as ``F.conv3d(x, weight, bias, padding=k // 2)``.

    Args:
        x: ``[B, C, D, H, W]``; weight: ``[O, C, k, k, k]`` (odd k); bias: ``[O]`` or None.

    Returns:
        ``[B, O, D, H, W]``.
    """
    B, C, D, H, W = x.shape
    k = weight.shape[2]
    r = k // 2
    xs = F.pad(x, (0, 0, 0, 0, r, r)).transpose(1, 2).contiguous()  # [B, D + 2r, C, H, W]
    y = None
    for tap in range(k):
        part = F.conv2d(xs[:, tap:tap + D].reshape(B * D, C, H, W), weight[:, :, tap],
                        bias if tap == 0 else None, padding=r)
        y = part if y is None else y + part
    return y.view(B, D, -1, H, W).transpose(1, 2)


class Conv3d(nn.Conv3d):
    """``nn.Conv3d`` (same parameters and checkpoints) with a faster CPU path for small volumes.

    Example:
        >>> conv = Conv3d(4, 4, 3, padding=1)
        >>> x = torch.rand(1, 4, 4, 5, 6)
        >>> torch.allclose(conv(x), F.conv3d(x, conv.weight, conv.bias, padding=1), atol=1e-5)
        True
    """

    def _conv_forward(self, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        k = self.kernel_size[0]
        if (
            x.device.type == "cpu" and x.dim() == 5 and x.shape[0] == 1
            and x.dtype == torch.float32 and weight.dtype == torch.float32 and not torch.is_autocast_enabled("cpu")
            and x.shape[0] * x.shape[1] * x.shape[2] * x.shape[3] <= _ONEDNN_3D_MIN
            and self.kernel_size == (k, k, k) and k % 2 == 1 and self.stride == (1, 1, 1)
            and self.padding == (k // 2,) * 3 and self.dilation == (1, 1, 1) and self.groups == 1
            and self.padding_mode == "zeros"
        ):
            return conv3d_as_2d(x, weight, bias)
        return super()._conv_forward(x, weight, bias)


class _GradInLayout(torch.autograd.Function):
    """Identity whose backward returns the gradient in the forward input's memory format."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, memory_format: torch.memory_format) -> torch.Tensor:
        ctx.memory_format = memory_format
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        return grad.contiguous(memory_format=ctx.memory_format), None


def grad_in_layout(x: torch.Tensor) -> torch.Tensor:
    """``x``, with the gradient that flows back into it converted to ``x``'s channels-last layout.

    Slicing a channels-last volume (the depth head's ``[:, 0]``) has a default-layout backward
    (a zero-filled volume with the slice copied in). Batch norm, ReLU, pooling and upsampling pass
    that layout on backward, and where it meets the channels-last gradient of another branch (every
    residual connection) the sum is a strided pass several times slower than in one layout, and
    every convolution's backward reorders it. Converting it where it enters keeps the backward in
    one layout. A no-op for default-layout tensors (the fp32 path) and without autograd.
    """
    fmt = channels_last_format(x)
    if fmt is None or not (torch.is_grad_enabled() and x.requires_grad):
        return x
    return _GradInLayout.apply(x, fmt)


def channels_last_format(x: torch.Tensor) -> torch.memory_format | None:
    """``channels_last`` / ``channels_last_3d`` when ``x`` (4D / 5D) is laid out so, and not also
    contiguous in the default layout (single-channel or single-pixel maps are both); else None."""
    if x.dim() not in (4, 5) or x.is_contiguous():
        return None
    fmt = torch.channels_last if x.dim() == 4 else torch.channels_last_3d
    return fmt if x.is_contiguous(memory_format=fmt) else None


def _conv(dims: int, cin: int, cout: int, kernel: int, stride: int = 1) -> nn.Module:
    cls = nn.Conv2d if dims == 2 else Conv3d
    return cls(cin, cout, kernel, stride=stride, padding=kernel // 2)


class PreActConv(nn.Module):
    """``conv(relu(norm(x)))``: DeepV2D's ``conv2d`` / ``conv3d`` helpers (3x3 or 3x3x3).

    Args:
        cin, cout: channels.
        dims: 2 or 3.
        norm: normalisation kind (see :func:`norm_layer`).
        stride: convolution stride.
        kernel: kernel size (3).

    Example:
        >>> PreActConv(8, 16, dims=3)(torch.zeros(1, 8, 4, 4, 4)).shape
        torch.Size([1, 16, 4, 4, 4])
    """

    def __init__(self, cin: int, cout: int, dims: int = 2, norm: str = "batch", stride: int = 1,
                 kernel: int = 3, momentum: float = 0.1) -> None:
        super().__init__()
        self.norm = norm_layer(norm, cin, dims, momentum)
        self.conv = _conv(dims, cin, cout, kernel, stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.norm(x)
        # in place when the norm made a new tensor (never on x itself: residual paths read it);
        # a pass over the volume less, which matters for memory-bound 3D maps
        return self.conv(F.relu(y, inplace=y is not x))


def batch_norm_affine(norm: nn.Module) -> tuple[torch.Tensor, torch.Tensor] | None:
    """``(s, t)`` with ``norm(y) == s y + t`` per channel for an eval-mode batch norm; None for other norms.

    Example:
        >>> bn = nn.BatchNorm2d(3).eval(); _ = bn.running_mean.fill_(1.0), bn.running_var.fill_(4.0)
        >>> s, t = batch_norm_affine(bn); y = torch.randn(2, 3, 4, 4)
        >>> torch.allclose(bn(y), s.view(1, 3, 1, 1) * y + t.view(1, 3, 1, 1), atol=1e-6)
        True
    """
    bn, shift = (norm.norm, norm.bias) if isinstance(norm, ShiftBatchNorm) else (norm, None)
    if not isinstance(bn, nn.modules.batchnorm._BatchNorm) or bn.training or bn.running_var is None:
        return None
    s = torch.rsqrt(bn.running_var + bn.eps)
    if bn.affine:
        s = s * bn.weight
        t = bn.bias - s * bn.running_mean
    else:
        t = -s * bn.running_mean
    if shift is not None:
        t = t + shift
    return s, t


def _autocast_dtype(device: torch.device) -> torch.dtype | None:
    return torch.get_autocast_dtype(device.type) if torch.is_autocast_enabled(device.type) else None


def preact_pair(first: PreActConv, second: PreActConv, x: torch.Tensor) -> torch.Tensor:
    """``second(first(x))``, where the output of ``first`` feeds nothing but ``second``.

    In eval mode without gradients, ``second``'s batch norm is folded into ``first``'s
    convolution, ``W' = s W``, ``b' = s b + t`` (:func:`batch_norm_affine`): one pass less over a
    memory-bound map. The folded weights are computed once, in the autocast dtype the convolution
    runs in, and reused until a parameter or running statistic changes (their version counters).

    Example:
        >>> a, b = PreActConv(4, 4, dims=3), PreActConv(4, 4, dims=3)
        >>> _ = a.eval(), b.eval(); x = torch.randn(1, 4, 4, 6, 6)
        >>> with torch.no_grad():
        ...     torch.allclose(preact_pair(a, b, x), b(a(x)), atol=1e-5)
        True
    """
    if first.training or second.training or torch.is_grad_enabled():
        return second(first(x))
    folded = _folded_weights(first.conv, second.norm, x.device)
    if folded is None:
        return second(first(x))
    y = first.norm(x)
    y = first.conv._conv_forward(F.relu(y, inplace=y is not x), *folded)
    return second.conv(F.relu(y, inplace=True))


def _folded_weights(conv: nn.Module, norm: nn.Module, device: torch.device):
    dtype = _autocast_dtype(device)
    # every tensor the folded weights are made of, by storage and version: any change remakes them
    sources = [*conv.parameters(), *norm.parameters(), *norm.buffers()]
    # tensors made under torch.inference_mode (a model loaded there) have no version counter, so
    # a change to them could not be seen: fold them anew at every call instead of caching
    cached = not any(t.is_inference() for t in sources)
    key = (dtype, tuple((t.data_ptr(), t._version) for t in sources)) if cached else None
    cache = conv.__dict__.get("_folded")
    if cached and cache is not None and cache[0] == key:
        return cache[1]
    affine = batch_norm_affine(norm)
    if affine is None:
        return None
    s, t = affine
    shape = (-1,) + (1,) * (conv.weight.dim() - 1)
    weight = conv.weight * s.view(shape)
    bias = t if conv.bias is None else conv.bias * s + t
    if dtype is not None:  # cast once here, not by autocast at every call
        weight, bias = weight.to(dtype), bias.to(dtype)
    if cached:
        conv.__dict__["_folded"] = (key, (weight, bias))
    return weight, bias


class ResBlock2d(nn.Module):
    """Residual pair of pre-activation 3x3 convs; stride 2 moves the second conv and adds a 1x1
    strided projection on the skip path.

    Args:
        cin, cout: channels (``cin == cout`` unless ``stride == 2``).
        stride: 1 or 2.

    Example:
        >>> ResBlock2d(16, 32, stride=2)(torch.zeros(1, 16, 8, 8)).shape
        torch.Size([1, 32, 4, 4])
    """

    def __init__(self, cin: int, cout: int, stride: int = 1, norm: str = "batch", momentum: float = 0.1) -> None:
        super().__init__()
        if stride not in (1, 2):
            raise ValueError(f"stride: expected 1 or 2, got {stride}")
        if stride == 1 and cin != cout:
            raise ValueError(f"cin, cout: a stride-1 residual block keeps the width, got {cin} -> {cout}")
        self.conv1 = PreActConv(cin, cout, 2, norm, momentum=momentum)
        self.conv2 = PreActConv(cout, cout, 2, norm, stride=stride, momentum=momentum)
        self.skip = nn.Conv2d(cin, cout, 1, stride=2) if stride == 2 else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = preact_pair(self.conv1, self.conv2, x)
        y += self.skip(x)  # in place on the fresh conv output: no extra volume
        return y


def upsample_like(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Nearest-neighbour 2x upsampling of ``x`` cropped to ``ref``'s spatial size (2D or 3D).

    The pooled map has ``ceil(n / 2)`` cells, so its 2x upsampling covers ``ref`` and the crop
    removes only the padding cell of odd sizes.
    """
    with torch.autocast(x.device.type, enabled=False):  # exact in any dtype: no fp32 round trip
        up = F.interpolate(x, scale_factor=2, mode="nearest")
    if up.shape[2:] == ref.shape[2:]:
        return up  # no crop: a slice would make the in-place sum that follows a copy in backward
    slices = [slice(None), slice(None)] + [slice(0, n) for n in ref.shape[2:]]
    return up[tuple(slices)]


class Hourglass(nn.Module):
    """A recursive hourglass of ``levels`` levels in 2D or 3D (DeepV2D's ``hourglass_2d/3d``).

    At each level: a residual pair at the current width, 2x max pooling, a conv to ``dim + expand``
    channels, the next level (or, at the bottom, one conv in 2D and a residual pair in 3D), a conv
    back to ``dim``, nearest upsampling and the skip sum.

    Args:
        dim: channels in and out.
        levels: number of 2x poolings (the input size should be divisible by ``2**levels``).
        expand: channels added per level.
        dims: 2 or 3.
        norm: normalisation kind.

    Example:
        >>> hg = Hourglass(8, levels=2, expand=4, dims=3)
        >>> hg(torch.zeros(1, 8, 4, 8, 8)).shape
        torch.Size([1, 8, 4, 8, 8])
    """

    def __init__(self, dim: int, levels: int, expand: int, dims: int = 2, norm: str = "batch",
                 momentum: float = 0.1) -> None:
        super().__init__()
        if levels < 1:
            raise ValueError(f"levels: expected >= 1, got {levels}")
        inner = dim + expand
        self.dims = dims
        self.res1 = PreActConv(dim, dim, dims, norm, momentum=momentum)
        self.res2 = PreActConv(dim, dim, dims, norm, momentum=momentum)
        self.down = PreActConv(dim, inner, dims, norm, momentum=momentum)
        if levels > 1:
            self.inner = Hourglass(inner, levels - 1, expand, dims, norm, momentum)
        elif dims == 2:
            self.inner = PreActConv(inner, inner, dims, norm, momentum=momentum)
        else:
            self.inner = _Residual(PreActConv(inner, inner, dims, norm, momentum=momentum),
                                   PreActConv(inner, inner, dims, norm, momentum=momentum))
        self.up = PreActConv(inner, dim, dims, norm, momentum=momentum)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        r = preact_pair(self.res1, self.res2, x)
        r += x  # x + conv(conv(x)), in place on the fresh conv output
        x = r
        pool = F.max_pool2d if self.dims == 2 else F.max_pool3d
        # autocast runs max_pool3d in fp32; a max is exact in bf16, so skip the two casts
        with torch.autocast(x.device.type, enabled=False):
            pooled = pool(x, 2, ceil_mode=True)
        low = self.up(self.inner(self.down(pooled)))
        up = upsample_like(low, x)
        up += x
        return up


class _Residual(nn.Module):
    """``x + b(a(x))``."""

    def __init__(self, a: nn.Module, b: nn.Module) -> None:
        super().__init__()
        self.a, self.b = a, b

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = preact_pair(self.a, self.b, x)
        y += x
        return y


class Stem(nn.Module):
    """Image encoder to 1/4 resolution shared by the motion and depth networks.

    7x7 conv stride 2 to ``stem_dim``, ``stem_blocks`` residual blocks at 1/2, one strided residual
    block to ``dim`` and ``blocks - 1`` more at 1/4.

    Args:
        stem_dim, stem_blocks: width and blocks at 1/2 resolution.
        dim, blocks: width and blocks (the first one strided) at 1/4 resolution.

    Example:
        >>> Stem(8, 1, 16, 2, norm="none")(torch.zeros(2, 3, 32, 48)).shape
        torch.Size([2, 16, 8, 12])
    """

    def __init__(self, stem_dim: int, stem_blocks: int, dim: int, blocks: int, norm: str = "batch",
                 momentum: float = 0.1) -> None:
        super().__init__()
        self.conv = nn.Conv2d(3, stem_dim, 7, stride=2, padding=3)
        layers = [ResBlock2d(stem_dim, stem_dim, 1, norm, momentum) for _ in range(stem_blocks)]
        layers.append(ResBlock2d(stem_dim, dim, 2, norm, momentum))
        layers += [ResBlock2d(dim, dim, 1, norm, momentum) for _ in range(blocks - 1)]
        self.blocks = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.blocks(self.conv(x))


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def he_init(module: nn.Module) -> None:
    """He (Kaiming) normal initialisation of every conv in ``module``, zero biases.

    The pose-initialisation CNN and the residual-flow U-Net are plain ReLU stacks without
    normalisation, 10 to 20 layers deep; with PyTorch's default initialisation their activations
    (and gradients) shrink layer after layer and the networks barely train at first. He
    initialisation keeps the activation variance constant through ReLU layers.
    """
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d, nn.Conv3d)):
            nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
