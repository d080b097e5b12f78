"""The strategy interface shared by RAG and every baseline."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import torch

from ragstereo.continual.supervision import Supervision
from ragstereo.data.benchmarks import Scene
from ragstereo.continual.presets import Preset
from ragstereo.core.seeds import derive_seed
from ragstereo.tasks.task import task_of
from ragstereo.train.trainer import JsonlLog, TrainTarget, fit


@dataclass
class StrategyContext:
    """What every strategy gets: the preset's sizes, the device, the run's seed and its log."""

    preset: Preset
    device: torch.device
    seed: int = 0
    logger: JsonlLog = field(default_factory=lambda: JsonlLog(None))
    progress: bool = True
    supervision: str = "supervised"  # or "self": no ground truth of a scene's training split is read
    proxy: Scene | None = None       # self mode: the labelled proxy source (preset.selfsup.proxy)
    init: object | None = None       # pretrained weights to start from (models.Initialisation); None: scratch
    view: Supervision = field(init=False, repr=False)  # what the mode lets a strategy read, and its loss

    def __post_init__(self):
        self.view = Supervision(self.supervision, self.preset, self.proxy)


class Strategy:
    """Learns scenes one after another; predicts with or without knowing the scene.

    A strategy with ``sees_all_scenes`` (joint training, the mixture of experts) is not
    continual: it trains once, on every scene's data, when the last scene arrives; the runner
    evaluates only that last row and its backward transfer is not defined.
    """

    name = "strategy"
    sees_all_scenes = False
    settings_type: type | None = None  # the strategy's own settings: a dataclass with from_preset(preset)
    tasks: tuple[str, ...] = ("stereo",)  # the networks' tasks it can learn (NetConfig.task)

    @classmethod
    def check_task(cls, task: str, supervision: str = "supervised") -> None:
        """Refuse a task this method cannot learn, or its self-supervised mode where the task has none (a
        ValueError naming what can)."""
        if task not in cls.tasks:
            raise ValueError(f"{cls.name} learns {' and '.join(cls.tasks)} only, not the {task} "
                             "task (depth and detection: rag, finetune, expert-gate, learn-to-grow, joint)")
        if supervision == "self" and not task_of(task).photometric:
            raise ValueError(f"the {task} task has no self-supervised mode (no photometric loss): it trains "
                             "with its labels only")

    def __init__(self, context: StrategyContext):
        self.check_task(context.preset.net.task, context.supervision)
        self.context = context
        self.settings = None if self.settings_type is None else self.settings_type.from_preset(context.preset)
        self.scenes: list[str] = []
        self.stream: list[Scene] = []

    # -- training helpers shared by the strategies ------------------------------------------------

    def seed_of(self, *keys: int | str) -> int:
        """The seed of one random stream of this run: ``seeds.derive_seed(run seed, *keys)``, keys such
        as ``(scene index, "train")`` or ``("proxy",)`` for what happens before the first scene."""
        return derive_seed(self.context.seed, *keys)

    @property
    def view(self) -> Supervision:
        return self.context.view

    def initialise(self, net: torch.nn.Module) -> torch.nn.Module:
        """A new base network of this strategy: from the pretrained base weights with ``--init``."""
        return self.context.init.base_weights(net) if self.context.init is not None else net

    def fit(self, net: torch.nn.Module, records, val, desc: str, seed: int, steps: int | None = None,
            extra_loss=None, params=None, predict=None, supervised: bool = False) -> dict:
        """Train ``net`` (or ``params`` through ``predict``) on ``records``; ``supervised`` forces
        ground-truth training (the proxy) whatever the mode."""
        ctx = self.context
        config = self.context.preset.train if supervised else self.view.train_config()
        if steps is not None:
            config = replace(config, steps=steps)
        records = list(records) if supervised else self.view.train_records(records)
        return fit(TrainTarget(net, predict, params), records, val, config, device=ctx.device, seed=seed,
                   logger=ctx.logger, desc=desc, progress=ctx.progress, extra_loss=extra_loss)

    def pretrain_on_proxy(self, net: torch.nn.Module) -> dict | None:
        """Self mode: supervised pre-training on the proxy source, the start of every baseline."""
        if not self.view.self_supervised:
            return None
        proxy = self.context.proxy
        return self.fit(net, proxy.train, proxy.val, f"pretrain {proxy.name}", self.seed_of("proxy"),
                        steps=self.context.preset.selfsup.pretrain_steps, supervised=True)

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
