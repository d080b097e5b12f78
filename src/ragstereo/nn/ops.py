"""Candidate operations of the searchable cells, in a registry per network part.

Feature Net cells work on 2D feature maps (B, C, H, W); Matching Net cells on 4D cost volumes
(B, C, S1, S2, S3), whose three spatial axes may be in any order (see ``network.py``). Every op
keeps its input's channels and size.
"""

from __future__ import annotations

import sys
from typing import Callable

import torch
import torch.nn as nn
import torch.nn.functional as F


class Conv3d(nn.Conv3d):
    """``nn.Conv3d`` that keeps batch-1 CPU volumes on oneDNN.

    ``F.conv3d`` sends a float32 batch-1 volume with C * S1 * S2 <= 20480 to a native kernel
    4-7x slower than oneDNN's: the 1/6 and 1/12 levels of a 120 x 264 pair at inference. Those
    call oneDNN's op directly; every other case is ``F.conv3d``, which picks oneDNN itself.
    """

    def _conv_forward(self, x, weight, bias):
        n, c, s1, s2 = x.shape[:4]
        if (n == 1 and c * s1 * s2 <= 20480 and x.device.type == "cpu" and x.dtype == weight.dtype == torch.float32
                and self.groups == 1 and self.padding_mode == "zeros" and self.dilation == (1, 1, 1)
                and not torch.is_autocast_enabled("cpu") and torch.backends.mkldnn.is_available()
                and not torch.compiler.is_compiling() and not torch.jit.is_tracing()):  # export sees plain conv3d
            return torch.ops.aten.mkldnn_convolution(x, weight, bias, self.padding, self.stride, self.dilation, 1)
        return F.conv3d(x, weight, bias, self.stride, self.padding, self.dilation, self.groups)


def inference_folds() -> bool:
    """Whether a forward pass may fold BatchNorm into the convolution before it: no gradients are
    taken (``torch.inference_mode`` or ``no_grad``) and no graph is being traced or exported (those
    see the modules as they are). ``torch.onnx`` is asked only once something imported it (no export
    runs without it): the attribute alone imports it, 45 ms of a ``predict``."""
    return not (torch.is_grad_enabled() or torch.compiler.is_compiling() or torch.jit.is_tracing()
                or ("torch.onnx" in sys.modules and torch.onnx.is_in_onnx_export()))


class ConvBNReLU(nn.Sequential):
    """k x k (x k) convolution, BatchNorm, ReLU. ``dims`` is 2 or 3.

    Without gradients and with BatchNorm in eval mode (inference) the BatchNorm is folded into the
    convolution's weights and bias (one pass over the output instead of two; the same function up to
    float rounding). :meth:`folded_affine` and :meth:`activate` split the unit at its one non-linearity, so
    a cell can resample between them (:func:`ragstereo.nn.cell.resample` commutes with an affine map).
    """

    def __init__(self, c_in: int, c_out: int, dims: int, kernel: int = 3, stride: int = 1,
                 bn: bool = True, relu: bool = True):
        conv = (nn.Conv2d if dims == 2 else Conv3d)(c_in, c_out, kernel, stride, kernel // 2, bias=not bn)
        if dims == 3:  # channels-last kernels: CPU conv3d backward is about 2x faster with them
            conv.weight.data = conv.weight.data.contiguous(memory_format=torch.channels_last_3d)
        layers: list[nn.Module] = [conv]
        if bn:
            layers.append((nn.BatchNorm2d if dims == 2 else nn.BatchNorm3d)(c_out))
        if relu:
            layers.append(nn.ReLU(inplace=False))
        super().__init__(*layers)

    @property
    def conv(self) -> nn.Module:
        return self[0]

    @property
    def bn(self) -> nn.Module | None:
        return self[1] if len(self) > 1 and isinstance(self[1], nn.modules.batchnorm._BatchNorm) else None

    def folds(self) -> bool:
        """Whether this forward pass folds the BatchNorm (see the class)."""
        bn = self.bn
        return bn is not None and not bn.training and bn.track_running_stats and inference_folds()

    def folded_affine(self, x: torch.Tensor) -> torch.Tensor:
        """The convolution and the BatchNorm as one convolution, without the ReLU (only where :meth:`folds`)."""
        bn = self.bn
        scale = bn.weight * torch.rsqrt(bn.running_var + bn.eps)
        weight = self.conv.weight * scale.view(-1, *([1] * (self.conv.weight.dim() - 1)))
        bias = bn.bias - bn.running_mean * scale
        if self.conv.bias is not None:
            bias = bias + self.conv.bias * scale
        return self.conv._conv_forward(x, weight, bias)

    def activate(self, x: torch.Tensor) -> torch.Tensor:
        """The ReLU where the unit has one (in place on an inference pass's own output)."""
        if not isinstance(self[-1], nn.ReLU):
            return x
        return torch.relu_(x) if not torch.is_grad_enabled() else torch.relu(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.folds():
            return super().forward(x)
        return self.activate(self.folded_affine(x))


def _conv(channels: int, dims: int) -> nn.Module:
    return ConvBNReLU(channels, channels, dims)


def _skip(channels: int, dims: int) -> nn.Module:
    return nn.Identity()


# part -> op name -> factory(channels, dims) -> module
OPS: dict[str, dict[str, Callable[[int, int], nn.Module]]] = {
    "feature": {"conv": _conv, "skip": _skip},
    "matching": {"conv": _conv, "skip": _skip},
}

PARTS = tuple(OPS)
PART_DIMS = {"feature": 2, "matching": 3}  # the stereo network's; the depth network's Matching Net is 2D


def op_names(part: str) -> tuple[str, ...]:
    return tuple(OPS[part])


def make_op(part: str, name: str, channels: int, dims: int | None = None) -> nn.Module:
    """Op ``name`` of ``part`` on ``channels`` channels, 2D or 3D (``dims``; default the part's in stereo)."""
    try:
        factory = OPS[part][name]
    except KeyError:
        raise ValueError(f"unknown op {name!r} for the {part} net; known: {sorted(OPS.get(part, {}))}") from None
    return factory(channels, dims or PART_DIMS[part])
