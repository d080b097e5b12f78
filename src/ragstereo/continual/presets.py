"""Named presets: the sizes of everything that scales between a smoke test and the paper.

``smoke`` runs in seconds on 2 CPU cores (tests and CI), ``cpu`` is the default of the CLI
(the embedded benchmark on a laptop-class CPU), ``paper`` follows the paper's settings for real
data on a GPU (crop 384 x 192, maxdisp 192).
"""

from __future__ import annotations

import math
import types
import typing
from dataclasses import dataclass

from ragstereo.data.synthetic import RENDER_SIZES, RenderSize
from ragstereo.nn.network import NetConfig
from ragstereo.router.router import RouterConfig
from ragstereo.search.cells import SearchConfig
from ragstereo.search.growth import GrowthConfig
from ragstereo.train.trainer import TrainConfig


@dataclass(frozen=True)
class BaselineConfig:
    """Settings of the baselines (ours where the papers leave them open)."""

    ewc_lambda: float = 100.0     # penalty weight; the stereo loss is a mean over pixels
    ewc_mode: str = "separate"    # separate: one Fisher and anchor per scene; online: one running Fisher
    ewc_gamma: float = 1.0        # online EWC: decay of the old Fisher
    fisher_samples: int = 32      # training crops (batch 1) the diagonal Fisher is estimated on
    memory: float = 0.1           # iCaRL: exemplars per scene, as a share of its training pairs
    distill_weight: float = 1.0   # iCaRL and Expert Gate (learning without forgetting)
    relatedness: float = 0.85     # Expert Gate: distil from the related expert above, fine-tune below
    moe_k: int = 2                # mixture of experts: experts per frame
    moe_balance: float = 0.01     # importance and load balancing losses


@dataclass(frozen=True)
class SelfSupConfig:
    """Self-supervised mode: the proxy source and the growth settings the paper uses there."""

    proxy: str = "synthetic-proxy"  # a benchmark whose first scene has ground truth
    pretrain_steps: int = 300       # supervised steps on the proxy before adapting to a scene
    c0: float = 5.0                 # growth: iteration record of old units
    phi_ratio: float = 1.0          # growth target phi = Phi (the base network's parameters)
    transfer: bool = True           # colour-transfer the proxy to each scene (off: an ablation)
    adapt_lr: float | None = None   # learning rate of the self-supervised adaptation (None: train.lr)
    adapt_crop: tuple[int, int] | None = None  # crop of the self-supervised adaptation (None: train.crop)
    adapt_steps: int | None = None  # adaptation steps per scene (None: train.steps)


@dataclass(frozen=True)
class Preset:
    name: str
    synthetic: RenderSize   # image size and pairs per scene of the procedural benchmarks
    net: NetConfig
    train: TrainConfig      # per scene
    search: SearchConfig    # cell-level search per scene
    growth: GrowthConfig    # network-level growth per scene (from the second)
    router: RouterConfig = RouterConfig()  # the Scene Router's autoencoders
    baselines: BaselineConfig = BaselineConfig()
    selfsup: SelfSupConfig = SelfSupConfig()


PRESETS: dict[str, Preset] = {
    "smoke": Preset("smoke", RENDER_SIZES["smoke"],
                    NetConfig(maxdisp=24, feature_width=4, matching_width=4),
                    TrainConfig(steps=4, batch_size=2, crop=(36, 72), val_every=4, warmup=1),
                    SearchConfig(epochs=2, steps_per_epoch=1, val_pairs=1, samples_per_epoch=2, recalibrate=1),
                    GrowthConfig(epochs=3, steps_per_epoch=1, val_pairs=1, samples_per_epoch=2, recalibrate=1),
                    RouterConfig(steps=30),
                    BaselineConfig(fisher_samples=2), SelfSupConfig(pretrain_steps=2)),
    "cpu": Preset("cpu", RENDER_SIZES["cpu"],
                  NetConfig(maxdisp=36, feature_width=8, matching_width=8),
                  TrainConfig(steps=300, batch_size=2, crop=(72, 144), lr=1e-3, val_every=100),
                  # several samples scored per epoch on the same weights, each after its BatchNorm statistics
                  # were rebuilt: 8 single-sample epochs leave the search at chance (docs/design.md, "Cell search")
                  SearchConfig(epochs=8, steps_per_epoch=8, val_pairs=4, samples_per_epoch=4, grace_epochs=1,
                               recalibrate=2, guard_steps=50),
                  GrowthConfig(epochs=8, steps_per_epoch=8, val_pairs=4, samples_per_epoch=4, grace_epochs=1,
                               recalibrate=2),
                  # self-supervised adaptation: at the training's lr on 72 x 144 crops the photometric loss
                  # shrinks near disparities and undoes the proxy pre-training; a tenth of the lr on nearly
                  # whole images, for about the same pixels per scene, improves on it (docs/results.md, "Cell search")
                  selfsup=SelfSupConfig(adapt_lr=1e-4, adapt_crop=(120, 252), adapt_steps=100)),
    "paper": Preset("paper", RENDER_SIZES["paper"],
                    NetConfig(maxdisp=192, feature_width=8, matching_width=8),
                    TrainConfig(steps=20000, batch_size=4, crop=(192, 384), lr=1e-3, val_every=1000, workers=4,
                                eval_batch=1),
                    SearchConfig(epochs=100, steps_per_epoch=200, val_pairs=200, samples_per_epoch=4, grace_epochs=10,
                                 recalibrate=8),
                    GrowthConfig(epochs=100, steps_per_epoch=200, val_pairs=200, samples_per_epoch=4, grace_epochs=10,
                                 recalibrate=8)),
}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; known: {sorted(PRESETS)}") from None


_SECTIONS = {"synthetic": RenderSize, "net": NetConfig, "train": TrainConfig, "search": SearchConfig,
             "growth": GrowthConfig, "router": RouterConfig, "baselines": BaselineConfig, "selfsup": SelfSupConfig}


def added_at_default(key: str, value) -> bool:
    """Whether the dotted settings ``key`` (``...growth.budget``) names a field of a preset section at its
    dataclass default: a setting added after a run was recorded, at the value that computes as before
    (a new option defaults to the old behaviour; a change of what a default computes bumps the runner's
    NUMERICS instead)."""
    from dataclasses import MISSING, fields

    parts = key.split(".")
    if len(parts) < 2 or parts[-2] not in _SECTIONS:
        return False
    for field in fields(_SECTIONS[parts[-2]]):
        if field.name == parts[-1] and field.default is not MISSING:
            default = list(field.default) if isinstance(field.default, tuple) else field.default
            return default == value
    return False


LARGEST = 10 ** 7  # no count of steps, pairs or pixels is larger: a bigger one is a typo


def checked_setting(where: str, value, hint):
    """``value`` as the setting of type ``hint`` needs it (lists become tuples), or a ValueError naming
    ``where``: a count is a whole number in 0..10^7, any other number finite and not negative."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        options = [h for h in typing.get_args(hint) if h is not type(None)]
        return None if value is None else checked_setting(where, value, options[0])
    if typing.get_origin(hint) is tuple:
        item, *rest = typing.get_args(hint)
        if not isinstance(value, (list, tuple)) or (rest and rest != [Ellipsis] and len(value) != len(rest) + 1):
            raise ValueError(f"{where} must be a list{'' if rest == [Ellipsis] else f' of {len(rest) + 1}'} "
                             f"({item.__name__}s), got {value!r}")
        return tuple(checked_setting(f"{where}[{k}]", v, item) for k, v in enumerate(value))
    if hint is bool:
        ok = isinstance(value, bool)
    elif hint is int:
        ok = isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= LARGEST
    elif hint is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0
    else:
        ok = isinstance(value, hint)
    if not ok:
        kind = {bool: "true or false", int: f"a whole number from 0 to {LARGEST}",
                float: "a finite number, not negative"}.get(hint, f"a {getattr(hint, '__name__', hint)}")
        raise ValueError(f"{where} must be {kind}, got {value!r}")
    return float(value) if hint is float else value


def _check_keys(data: dict, cls, where: str) -> set[str]:
    """The field names of dataclass ``cls``; an error naming the first key of ``data`` that is not one."""
    from dataclasses import fields

    names = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"unknown settings key '{where}.{unknown[0]}'; known: {sorted(names)}")
    return names


def preset_from_dict(data: dict) -> Preset:
    """The preset a run's ``config.yaml`` ``settings`` describe; an unknown key is an error naming it."""
    if not isinstance(data, dict):
        raise ValueError(f"settings must be a mapping, got {type(data).__name__}")
    known = _check_keys(data, Preset, "settings")
    values = {}
    for key, value in data.items():
        if key not in _SECTIONS:
            values[key] = value
            continue
        cls = _SECTIONS[key]
        if not isinstance(value, dict):
            raise ValueError(f"settings.{key} must be a mapping, got {value!r}")
        _check_keys(value, cls, f"settings.{key}")
        hints = typing.get_type_hints(cls)
        value = {k: checked_setting(f"settings.{key}.{k}", v, hints[k]) for k, v in value.items()}
        try:
            values[key] = cls(**value)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"settings.{key}: {exc}") from None
    missing = sorted(known - set(values) - {"router", "baselines", "selfsup"})
    if missing:
        raise ValueError(f"settings lack {missing}")
    return Preset(**values)
