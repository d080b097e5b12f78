"""LEAStereo-lite: Feature Net, concatenation cost volume, Matching Net, soft-argmin.

The network is a sequence of named layers, each holding one *unit* (a stem, a cell or the head):

    feature_stem0 (3x3, stride 1), feature_stem1 (3x3, stride 3), feature_stem2 (3x3, stride 1),
    feature_cell0..3 along ``feature_path`` over the 1/3 and 1/6 levels, ending at 1/3;
    concatenation cost volume at 1/3 over maxdisp / 3 disparities;
    matching_stem0, matching_stem1 (3x3x3), matching_cell0..7 along ``matching_path`` over
    1/3, 1/6, 1/12; matching_head (3x3x3 to one channel, upsampled to 1/3 when needed);
    trilinear upsampling to (maxdisp, H, W) and soft-argmin over disparities 0 .. maxdisp - 1.

:func:`forward_units` runs any mapping of layer name -> unit, so a growing model can run a
scene's path through the same code. The cost volume's three spatial axes are stored in the
order ``volume_layout`` names: PyTorch's CPU conv3d sends small batch-1 volumes whose dims 2
and 3 are small to a slow native path, and putting the two largest dims first avoids it. All
3D ops are symmetric in the three axes, so a layout is a relabelling of the same network (a
test permutes the kernels and checks the outputs agree).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Mapping

import torch
import torch.nn as nn
import torch.nn.functional as F

from ragstereo.nn.cell import Cell, SuperCell, inherit_weights, resample
from ragstereo.nn.genotype import BASE_GENOTYPE, STEPS, Genotype
from ragstereo.nn.ops import ConvBNReLU
from ragstereo.tasks.task import task_of

LAYOUTS = {"dhw": (2, 3, 4), "whd": (4, 3, 2), "hwd": (3, 4, 2)}  # axes of (B, C, D, H, W) kept, in order


@dataclass(frozen=True)
class NetConfig:
    """Architecture hyperparameters; the defaults are the paper's lite model."""

    maxdisp: int = 192
    feature_width: int = 8      # node width of a Feature Net cell at 1/3 (doubles per level)
    matching_width: int = 8     # node width of a Matching Net cell at 1/3 (doubles per level)
    feature_path: tuple[int, ...] = (0, 1, 1, 0)
    matching_path: tuple[int, ...] = (0, 1, 2, 2, 1, 1, 0, 0)
    volume_layout: str = "whd"
    task: str = "stereo"        # stereo | depth: monocular depth from the same cells (paper section 7.1) |
                                # detection: 3D boxes beside the disparity (section 7.2)
    max_depth: float = 80.0     # depth: the head's range, metres (max_depth * sigmoid, as NewCRFs)
    classes: tuple[str, ...] = ("Car", "Pedestrian")  # detection: the classes its head finds (the first is scored)

    def __post_init__(self):
        if self.maxdisp % 12 or self.maxdisp <= 0:
            raise ValueError(f"maxdisp must be a positive multiple of 12, got {self.maxdisp}")
        if not self.feature_path or self.feature_path[-1] != 0 or max(self.feature_path) > 1:
            raise ValueError(f"feature_path must use levels 0 (1/3) and 1 (1/6) and end at 0, got {self.feature_path}")
        if not self.matching_path or max(self.matching_path) > 2 or min(self.matching_path) < 0:
            raise ValueError(f"matching_path must use levels 0..2, got {self.matching_path}")
        for path in (self.feature_path, self.matching_path):
            if any(abs(b - a) > 1 for a, b in zip((0,) + tuple(path), path)):
                raise ValueError(f"a path moves at most one level per layer, got {path}")
        if self.volume_layout not in LAYOUTS:
            raise ValueError(f"volume_layout must be one of {sorted(LAYOUTS)}")
        task_of(self.task)  # a ValueError naming the tasks there are
        if not self.max_depth > 0:
            raise ValueError(f"max_depth must be positive, got {self.max_depth}")
        if not self.classes or len(set(self.classes)) != len(self.classes):
            raise ValueError(f"classes must name at least one class, each once, got {self.classes}")

    @property
    def matching_dims(self) -> int:
        """3 for the stereo Matching Net (cost volumes; a detector's too), 2 for the depth network's decoder."""
        return 2 if self.task == "depth" else 3

    @property
    def matcher(self) -> "NetConfig":
        """The stereo network whose units this one shares (itself for stereo and depth; a detector's
        Feature and Matching Nets are a stereo network's, so a stereo pretraining starts them)."""
        return replace(self, task="stereo", classes=NetConfig.classes) if self.task == "detection" else self

    @property
    def stride(self) -> int:
        """Input sizes are padded to a multiple of this (1/3 times the deepest level)."""
        return 3 * 2 ** max(max(self.feature_path), max(self.matching_path))

    def to_dict(self) -> dict:
        return asdict(self)

    def differences(self, other: "NetConfig") -> list[str]:
        """The names of the fields whose values differ from ``other``'s, sorted (empty: the same network)."""
        mine, theirs = self.to_dict(), other.to_dict()
        return sorted(k for k in mine if mine[k] != theirs[k])

    @classmethod
    def from_dict(cls, data: dict) -> "NetConfig":
        data = dict(data)
        for key in ("feature_path", "matching_path", "classes"):
            if key in data:
                data[key] = tuple(data[key])
        return cls(**data)


def layer_names(config: NetConfig) -> list[str]:
    """Every layer holding a unit, in forward order."""
    return (["feature_stem0", "feature_stem1", "feature_stem2"]
            + [f"feature_cell{k}" for k in range(len(config.feature_path))]
            + ["matching_stem0", "matching_stem1"]
            + [f"matching_cell{k}" for k in range(len(config.matching_path))]
            + ["matching_head"] + (["detection_head"] if config.task == "detection" else []))


def _channels(config: NetConfig) -> dict[str, tuple[int, int, int, float]]:
    """Per cell layer: (c_prev_prev, c_prev, width, scale of the previous output)."""
    out = {}
    cf, cm = config.feature_width, config.matching_width
    prev_prev, prev, level = 4 * cf, 4 * cf, 0
    for k, lv in enumerate(config.feature_path):
        width = cf * 2**lv
        out[f"feature_cell{k}"] = (prev_prev, prev, width, 2.0 ** (level - lv))
        prev_prev, prev, level = prev, STEPS * width, lv
    prev_prev, prev, level = STEPS * cm, STEPS * cm, 0
    for k, lv in enumerate(config.matching_path):
        width = cm * 2**lv
        out[f"matching_cell{k}"] = (prev_prev, prev, width, 2.0 ** (level - lv))
        prev_prev, prev, level = prev, STEPS * width, lv
    out["matching_head"] = (prev, prev, 1, 2.0**level)
    return out


class Head(nn.Module):
    """Last Matching Net output -> one score channel at 1/3 resolution."""

    def __init__(self, c_in: int, upscale: float, dims: int = 3):
        super().__init__()
        self.upscale = int(upscale)
        self.conv = ConvBNReLU(c_in, 1, dims, bn=False, relu=False)

    def forward(self, s0, s1):
        if self.upscale > 1:
            s1 = resample(s1, tuple(n * self.upscale for n in s1.shape[2:]))
        return self.conv(s1)


class Stem(nn.Module):
    """A stem: one conv + BN + ReLU on the previous layer's output (``s0`` is ignored)."""

    def __init__(self, c_in: int, c_out: int, dims: int, stride: int = 1):
        super().__init__()
        self.conv = ConvBNReLU(c_in, c_out, dims, stride=stride)

    def forward(self, s0, s1):
        return self.conv(s1)


def build_unit(config: NetConfig, layer: str, genotype: Genotype | None = None, supernet: bool = False) -> nn.Module:
    """The unit for ``layer``: stems and head are fixed; cells follow the genotype (or are supernet cells)."""
    cf, cm, md = config.feature_width, config.matching_width, config.matching_dims
    views = task_of(config).views  # the cost volume concatenates both views' features
    stems = {"feature_stem0": (3, 2 * cf, 2, 1), "feature_stem1": (2 * cf, 4 * cf, 2, 3),
             "feature_stem2": (4 * cf, 4 * cf, 2, 1), "matching_stem0": (views * STEPS * cf, STEPS * cm, md, 1),
             "matching_stem1": (STEPS * cm, STEPS * cm, md, 1)}
    if layer in stems:
        c_in, c_out, dims, stride = stems[layer]
        return Stem(c_in, c_out, dims, stride)
    if layer == "detection_head":
        from ragstereo.nn.detector import DetectionHead

        return DetectionHead(STEPS * cf, len(config.classes), config.maxdisp)
    c_pp, c_p, width, scale = _channels(config)[layer]
    if layer == "matching_head":
        return Head(c_p, scale, md)
    part = layer.split("_")[0]
    dims = 2 if part == "feature" else md
    if supernet:
        return SuperCell(part, c_pp, c_p, width, scale, dims)
    genotype = genotype or BASE_GENOTYPE
    return Cell(part, genotype.part(part), c_pp, c_p, width, scale, dims)


def cost_volume(left: torch.Tensor, right: torch.Tensor, levels: int, layout: str = "dhw") -> torch.Tensor:
    """Concatenation cost volume, built with views (no loop over shifts).

    ``left``, ``right``: (B, C, H, W). Returns (B, 2C, *axes) with the axes of (D, H, W) in the
    order of ``layout``, stored channels-last; entry d at column w holds left[w] and right[w - d],
    zero where w < d. Each half is written once into the volume's own memory (no concatenation or
    re-layout pass over it).
    """
    b, c, h, w = left.shape
    if torch.compiler.is_compiling():  # export: one slice per shift (the exporters lower unfold with fixed sizes)
        shifted = torch.stack([F.pad(right[..., : w - d], (d, 0)) for d in range(levels)], 3)
        mask = (torch.arange(w, device=left.device)[None, :] >= torch.arange(levels, device=left.device)[:, None])
        vol = torch.cat([left[:, :, :, None, :] * mask.to(left.dtype), shifted], dim=1).permute(0, 1, 3, 2, 4)
        return to_layout(vol, layout)
    axes = [(levels, h, w)[axis - 2] for axis in LAYOUTS[layout]]
    stored = torch.empty(b, *axes, 2 * c, dtype=left.dtype, device=left.device)  # channels-last memory
    volume = stored.permute(0, 4, 1, 2, 3)  # (B, 2C, *axes)
    vol = from_layout(volume, layout)  # a (B, 2C, D, H, W) view of it
    vol[:, :c] = left[:, :, None]
    for d in range(1, levels):
        vol[:, :c, d, :, :d] = 0
    vol[:, c:] = F.pad(right, (levels - 1, 0)).unfold(3, w, 1).flip(3).transpose(2, 3)  # right[w - d], 0 left of 0
    return volume


def to_layout(vol: torch.Tensor, layout: str) -> torch.Tensor:
    """(B, C, D, H, W) -> the axes order of ``layout``, stored channels-last (faster 3D convs on CPU)."""
    return vol.permute(0, 1, *LAYOUTS[layout]).contiguous(memory_format=torch.channels_last_3d)


def from_layout(vol: torch.Tensor, layout: str) -> torch.Tensor:
    """Inverse of :func:`to_layout`."""
    order = LAYOUTS[layout]
    inverse = [order.index(axis) + 2 for axis in (2, 3, 4)]
    return vol.permute(0, 1, *inverse)


def linear_resize_matrix(n_in: int, n_out: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """(n_out, n_in) matrix of 1D linear interpolation, ``align_corners=False``, edges clamped: the
    weights ``F.interpolate`` applies along one axis."""
    src = ((torch.arange(n_out, dtype=torch.float64) + 0.5) * (n_in / n_out) - 0.5).clamp(min=0)
    low = src.floor().long().clamp(max=n_in - 1)
    high = (low + 1).clamp(max=n_in - 1)
    frac = src - low
    matrix = torch.zeros(n_out, n_in, dtype=torch.float64)
    rows = torch.arange(n_out)
    matrix.index_put_((rows, low), 1 - frac, accumulate=True)
    matrix.index_put_((rows, high), frac, accumulate=True)
    return matrix.to(device=device, dtype=dtype)


def soft_argmin(score: torch.Tensor, maxdisp: int, size: tuple[int, int]) -> torch.Tensor:
    """(B, 1, D/3, H/3, W/3) scores -> (B, H, W) disparity: expectation under softmax over 0..maxdisp-1.

    The scores are upsampled trilinearly (``align_corners=False``) to (maxdisp, H, W) as three 1D
    interpolations, each a matrix product (about 6x faster than ``F.interpolate`` on CPU, forward
    and backward, and closer to the exact result). It runs in float32 under any autocast: in
    bfloat16 the expectation over disparities would round to about 0.1 px.
    """
    with torch.autocast(score.device.type, enabled=False):
        return _soft_argmin(score.float(), maxdisp, size)


def _soft_argmin(score: torch.Tensor, maxdisp: int, size: tuple[int, int]) -> torch.Tensor:
    b, _, d, h, w = score.shape
    mats = [linear_resize_matrix(n, m, score.device, score.dtype) for n, m in zip((d, h, w), (maxdisp, *size))]
    up = score[:, 0] @ mats[2].t()                                   # (B, d, h, W)
    up = mats[1] @ up                                                 # (B, d, H, W)
    up = (mats[0] @ up.reshape(b, d, -1)).view(b, maxdisp, *size)     # (B, maxdisp, H, W)
    prob = F.softmax(up, dim=1)
    disps = torch.arange(maxdisp, device=score.device, dtype=prob.dtype).view(1, maxdisp, 1, 1)
    return (prob * disps).sum(1)


def _run_chain(units: Mapping[str, nn.Module], names: list[str], s0, s1):
    for name in names:
        s0, s1 = s1, units[name](s0, s1)
    return s1


def feature_layers(config: NetConfig) -> list[str]:
    """The Feature Net's layers (stems and cells), in forward order."""
    return layer_names(config)[: 3 + len(config.feature_path)]


def pad_to_stride(x: torch.Tensor, stride: int) -> torch.Tensor:
    """Replicate-pad the bottom and right of (B, C, H, W) to multiples of ``stride``."""
    ph, pw = (-x.shape[2]) % stride, (-x.shape[3]) % stride
    return F.pad(x, (0, pw, 0, ph), mode="replicate") if ph or pw else x


def forward_features(units: Mapping[str, nn.Module], config: NetConfig, images: torch.Tensor) -> torch.Tensor:
    """Feature Net output (B, STEPS * feature_width, H/3, W/3) of images already padded to the stride."""
    names = feature_layers(config)
    s = units[names[0]](None, images)
    return _run_chain(units, names[1:], images, s)


def forward_depth(units: Mapping[str, nn.Module], config: NetConfig, left: torch.Tensor) -> torch.Tensor:
    """Depth (B, H, W) in metres of the left images (B, 3, H, W): the Feature Net, the Matching Net's
    cells as a 2D decoder over its levels, the head's one channel upsampled (bilinear) to the
    input size and mapped to (0, max_depth) by a sigmoid."""
    h, w = left.shape[2:]
    x = pad_to_stride(left, config.stride)
    f = forward_features(units, config, x)
    score = _run_chain(units, layer_names(config)[3 + len(config.feature_path):], f, f)
    with torch.autocast(score.device.type, enabled=False):
        up = F.interpolate(score.float(), size=tuple(x.shape[2:]), mode="bilinear", align_corners=False)
        depth = config.max_depth * torch.sigmoid(up[:, 0])
    return depth[:, :h, :w]


def match_scores(units: Mapping[str, nn.Module], config: NetConfig, pair: torch.Tensor):
    """The left views' features (B, C, h, w) and the Matching Net's scores (B, 1, D/3, h, w) of ``pair``:
    the left views, then the right ones, stacked (2B, 3, H, W) and padded to the stride."""
    fl, fr = forward_features(units, config, pair).chunk(2, dim=0)
    vol = cost_volume(fl, fr, config.maxdisp // 3, config.volume_layout)
    match = layer_names(config.matcher)[3 + len(config.feature_path):]
    return fl, from_layout(_run_chain(units, match, vol, vol), config.volume_layout)


def forward_units(units: Mapping[str, nn.Module], config: NetConfig, left: torch.Tensor,
                  right: torch.Tensor) -> torch.Tensor:
    """Disparity (B, H, W) of the pair (B, 3, H, W) through the given unit per layer; for the
    depth task the depth of the left view (:func:`forward_depth`; the right view is not read), for
    the detection task its maps (:func:`ragstereo.nn.detector.forward_detection`).

    Inputs of any size are padded (replicate) to the network's stride and the result cropped.
    """
    if left.shape != right.shape:
        raise ValueError(f"left {tuple(left.shape)} and right {tuple(right.shape)} differ")
    if config.task == "depth":
        return forward_depth(units, config, left)
    if config.task == "detection":
        from ragstereo.nn.detector import forward_detection

        return forward_detection(units, config, left, right)
    h, w = left.shape[2:]
    x = pad_to_stride(torch.cat([left, right], 0), config.stride)
    _, score = match_scores(units, config, x)
    disp = soft_argmin(score, config.maxdisp, tuple(x.shape[2:]))
    return disp[:, :h, :w]


class StereoNet(nn.Module):
    """One path of units, built from a genotype, or the weight pool of every genotype (``supernet``):
    it runs one genotype's path at a time (:meth:`sample`), and :meth:`subnet` builds that path as a
    standalone network."""

    def __init__(self, config: NetConfig = NetConfig(), genotype: Genotype | None = None, supernet: bool = False):
        super().__init__()
        self.config = config
        self.genotype = None if supernet else (genotype or BASE_GENOTYPE)
        self.supernet = supernet
        self.units = nn.ModuleDict({n: build_unit(config, n, self.genotype, supernet) for n in layer_names(config)})

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return forward_units(self.units, self.config, left, right)

    def sample(self, genotype: Genotype) -> None:
        """Supernet only: run ``genotype``'s path (every cell of a part takes that part's nodes)."""
        if not self.supernet:
            raise RuntimeError("sample() is for the supernet")
        for unit in self.units.values():
            if isinstance(unit, SuperCell):
                unit.sample(genotype.part(unit.part))

    @property
    def path(self) -> Genotype:
        """The genotype the network runs: its own, or the supernet's sampled path."""
        if not self.supernet:
            return self.genotype
        cells = {u.part: u.nodes for u in self.units.values() if isinstance(u, SuperCell)}
        return Genotype(**{part: cells.get(part, BASE_GENOTYPE.part(part)) for part in ("feature", "matching")})

    def subnet(self, genotype: Genotype) -> "StereoNet":
        """Supernet only: the standalone network of ``genotype`` holding the pool's weights (and BatchNorm
        statistics) for it: in eval mode it computes what this supernet computes sampled with ``genotype``."""
        if not self.supernet:
            raise RuntimeError("subnet() is for the supernet")
        net = StereoNet(self.config, genotype)
        for name, unit in net.units.items():
            inherit_weights(unit, self.units[name])
        return net.to(next(self.parameters()).device)

    def active_modules(self) -> list[nn.Module]:
        """The modules that run for the current sample (every unit of a plain network)."""
        return [m for unit in self.units.values()
                for m in (unit.active() if isinstance(unit, SuperCell) else [unit])]


def load_from(net: StereoNet, source: StereoNet) -> None:
    """``source``'s weights into ``net``: the same network, or a stereo network's into a detector (whose
    Feature and Matching Nets are that network's; its detection head keeps its own)."""
    try:
        missing, unexpected = net.load_state_dict(source.state_dict(), strict=False)
    except RuntimeError as exc:  # tensors of other shapes
        raise RuntimeError(f"not the same network: {exc}") from None
    if unexpected or any(not k.startswith("units.detection_head.") for k in missing):
        raise RuntimeError(f"{len(missing)} tensors missing and {len(unexpected)} unexpected: not the same network")


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def inference_bytes(config: NetConfig, height: int, width: int, batch: int = 1) -> int:
    """About the peak memory of one forward pass at (height, width): the cost volume and the widest
    Matching Net states at 1/3 resolution, and the full-resolution score volume of the soft-argmin
    with its softmax (the largest tensors; float32)."""
    h, w = -(-height // config.stride) * config.stride, -(-width // config.stride) * config.stride
    if config.task == "depth":  # no volume: the widest 2D states at 1/3 and the full-size output
        return 4 * batch * ((h // 3) * (w // 3) * 2 * STEPS * (config.feature_width + config.matching_width) + 3 * h * w)
    cells = (h // 3) * (w // 3) * (config.maxdisp // 3)
    volume = cells * (2 * STEPS * config.feature_width + 2 * STEPS * config.matching_width)
    scores = 3 * h * w * config.maxdisp
    return 4 * batch * (volume + scores)
