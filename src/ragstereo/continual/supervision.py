"""What a strategy may read of a scene, and with which loss: the supervision mode, resolved once.

Supervised, a scene is its labelled training pairs and its held-out pairs. Self-supervised (paper
section 4.4), a scene's training pairs lose their labels (:meth:`Supervision.train_records`), the
loss becomes photometric + smoothness (the ``supervision`` field of the training settings that
:meth:`Supervision.train_config` returns, which ``training.stereo_loss`` reads), validation uses the
labelled proxy source's held-out pairs, and what needs labels on the scene itself (RAG's cell search
and growth) reads the proxy with its colours transferred to the scene. Strategies ask this object and
never branch on the mode themselves.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple, Sequence

from ragstereo.data.benchmarks import Scene
from ragstereo.data.colour import scene_colour_stats, with_colour_target
from ragstereo.data.records import StereoRecord
from ragstereo.continual.presets import Preset
from ragstereo.search.growth import GrowthConfig
from ragstereo.train.trainer import TrainConfig
from ragstereo.tasks.task import task_of

MODES = ("supervised", "self")


class Stage(NamedTuple):
    """One training stage of a scene: ``steps`` iterations of ``config`` on ``records``, validated on
    ``val``; ``key`` names it (in logs and in the seed of its batches)."""

    key: str
    records: list[StereoRecord]
    val: list[StereoRecord]
    config: TrainConfig
    desc: str


@dataclass(frozen=True)
class Supervision:
    mode: str
    preset: Preset
    proxy: Scene | None = None  # self mode: the labelled proxy source (preset.selfsup.proxy)

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"supervision must be supervised or self, got {self.mode!r}")
        if self.self_supervised and self.proxy is None:
            raise ValueError("self-supervised mode needs a proxy source with ground truth")
        if self.self_supervised and not task_of(self.preset.net).photometric:
            raise ValueError(f"the {self.preset.net.task} task has no self-supervised mode: it trains on ground truth")

    @property
    def self_supervised(self) -> bool:
        return self.mode == "self"

    def train_config(self, steps: int | None = None) -> TrainConfig:
        """The preset's training settings; in self mode with the photometric + smoothness loss (and
        ``selfsup.adapt_lr``, ``adapt_crop`` and ``adapt_steps`` where set); ``steps`` overrides."""
        config = self.preset.train
        if self.self_supervised:
            ss = self.preset.selfsup
            config = replace(config, supervision="self", lr=config.lr if ss.adapt_lr is None else ss.adapt_lr,
                             crop=config.crop if ss.adapt_crop is None else tuple(ss.adapt_crop),
                             steps=config.steps if ss.adapt_steps is None else ss.adapt_steps)
        return config if steps is None else replace(config, steps=steps)

    def train_records(self, records: Sequence[StereoRecord]) -> list[StereoRecord]:
        """Training records as a strategy may use them: without ground truth in self mode."""
        return [r.unlabelled() for r in records] if self.self_supervised else list(records)

    def val_records(self, scenes: Sequence[Scene]) -> list[StereoRecord]:
        """Held-out pairs to validate a model of ``scenes`` on: their own, or in self mode the proxy's
        (a scene's held-out pairs are its training data there)."""
        return list(self.proxy.val) if self.self_supervised else [r for scene in scenes for r in scene.val]

    def labelled_view(self, scene: Scene) -> tuple[list[StereoRecord], list[StereoRecord], dict | None]:
        """Labelled (train, val) pairs that stand for ``scene`` where labels are needed (cell search,
        growth), and what was done to get them: the scene's own; in self mode the proxy's, dressed in the
        scene's colours (statistics of its training images; their ground truth is never read)."""
        if not self.self_supervised:
            return list(scene.train), list(scene.val), None
        ss = self.preset.selfsup
        target = scene_colour_stats(scene.train) if ss.transfer else None
        log = {"proxy": self.proxy.name, "colour_target": target.to_dict() if target else None}
        return with_colour_target(self.proxy.train, target), with_colour_target(self.proxy.val, target), log

    def growth(self, config: GrowthConfig) -> GrowthConfig:
        """The growth settings of this mode: in self mode ``c0`` and ``phi`` from ``preset.selfsup``."""
        ss = self.preset.selfsup
        return replace(config, c0=ss.c0, phi_ratio=ss.phi_ratio) if self.self_supervised else config

    def unit_stages(self, scene: Scene, labelled: tuple[Sequence[StereoRecord], Sequence[StereoRecord]]) -> list[Stage]:
        """How a scene's new units train: supervised, on the scene; self, first on the labelled view
        (the transferred proxy, ``selfsup.pretrain_steps``), then adapted on the scene's unlabelled pairs."""
        if not self.self_supervised:
            return [Stage("train", list(scene.train), list(scene.val), self.preset.train, f"train {scene.name}")]
        train, val = labelled
        steps = self.preset.selfsup.pretrain_steps
        return [Stage("proxy", list(train), list(val), replace(self.preset.train, steps=steps),
                      f"pretrain {scene.name} on proxy"),
                Stage("train", self.train_records(scene.train), list(val), self.train_config(), f"adapt {scene.name}")]
