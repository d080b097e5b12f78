"""The strategy interface shared by RAG and every baseline."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import torch

from ragstereo.data.benchmarks import Scene
from ragstereo.presets import Preset
from ragstereo.training import JsonlLog


@dataclass
class StrategyContext:
    """What every strategy gets: the preset's sizes, the device, the run's seed and its log."""

    preset: Preset
    device: torch.device
    seed: int = 0
    logger: JsonlLog = field(default_factory=lambda: JsonlLog(None))
    progress: bool = True
    options: dict = field(default_factory=dict)


class Strategy:
    """Learns scenes one after another; predicts with or without knowing the scene.

    A strategy with ``sees_all_scenes`` (joint training, the mixture of experts) is not
    continual: it trains once, on every scene's data, when the last scene arrives; the runner
    evaluates only that last row and its backward transfer is not defined.
    """

    name = "strategy"
    sees_all_scenes = False

    def __init__(self, context: StrategyContext):
        self.context = context
        self.scenes: list[str] = []
        self.stream: list[Scene] = []

    def begin(self, stream: list[Scene]) -> None:
        """Called by the runner before the first scene (also when resuming) with the whole stream."""
        self.stream = list(stream)

    def learn(self, scene: Scene, index: int) -> dict:
        """Learn scene number ``index`` of the stream; returns facts for the log."""
        raise NotImplementedError

    def predict(self, left: torch.Tensor, right: torch.Tensor, scene: int | None = None) -> torch.Tensor:
        """Disparity (B, H, W); ``scene`` is the index of the scene the pair comes from, if known."""
        raise NotImplementedError

    def routers(self) -> dict[str, Callable[[torch.Tensor], torch.Tensor]]:
        """Named routers: left images (B, 3, H, W) -> the scene index chosen per frame (B,).

        The first is the one :meth:`predict` uses when the scene is not given; the runner
        evaluates every one against the oracle (the true scene's path). Default: none.
        """
        return {}

    def state(self) -> tuple[dict, dict[str, torch.Tensor]]:
        """Plain-data description and tensors, enough for :meth:`load_state` to rebuild it."""
        raise NotImplementedError

    def load_state(self, description: dict, tensors: dict[str, torch.Tensor]) -> None:
        raise NotImplementedError

    def parameter_counts(self) -> dict:
        """``total``, ``per_scene`` (parameters of each scene's model) and ``reused`` per scene."""
        raise NotImplementedError
