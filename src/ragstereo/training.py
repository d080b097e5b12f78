"""Training one model on one scene's records, and evaluating a predictor on records.

The loop is plain: random crops with colour augmentation shared by both views, an optimizer and
a schedule stepped per iteration (never by a loss value), gradient clipping, validation on
held-out pairs every ``val_every`` steps, a progress bar with loss and speed, and one JSON line
per logged event in ``metrics.jsonl``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from ragstereo.data.dataset import SceneDataset
from ragstereo.data.records import StereoRecord
from ragstereo.data.transforms import color_augment, random_crop
from ragstereo.losses import self_supervised_loss, supervised_loss
from ragstereo.metrics import StereoMeter

log = logging.getLogger(__name__)

Predictor = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 600
    batch_size: int = 2
    crop: tuple[int, int] = (72, 144)
    lr: float = 1e-3
    weight_decay: float = 0.0
    schedule: str = "cosine"     # cosine | constant, stepped per iteration
    warmup: int = 20
    grad_clip: float = 1.0
    augment: bool = True
    val_every: int = 200
    supervision: str = "supervised"  # supervised | self
    smooth_weight: float = 0.1
    workers: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


def lr_factor(step: int, config: TrainConfig) -> float:
    """Multiplier of the base learning rate at iteration ``step`` (linear warmup, then the schedule)."""
    if step < config.warmup:
        return (step + 1) / config.warmup
    if config.schedule == "constant":
        return 1.0
    if config.schedule == "cosine":
        progress = (step - config.warmup) / max(1, config.steps - config.warmup)
        return 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))
    raise ValueError(f"unknown schedule {config.schedule!r}; use cosine or constant")


def make_transform(config: TrainConfig):
    def transform(sample, generator):
        _, h, w = sample["left"].shape
        crop = (min(config.crop[0], h), min(config.crop[1], w))
        sample = random_crop(sample, crop, generator)
        return color_augment(sample, generator) if config.augment else sample
    return transform


def _collate(items: list[dict]) -> dict:
    out = {}
    for key in items[0]:
        values = [it[key] for it in items]
        out[key] = torch.stack(values) if isinstance(values[0], torch.Tensor) else values
    return out


def _batches(records: Sequence[StereoRecord], config: TrainConfig, seed: int, with_labels: bool) -> Iterator[dict]:
    """Endless shuffled batches, epoch after epoch, reproducible for a seed."""
    dataset = SceneDataset(records, make_transform(config), with_labels=with_labels, seed=seed)
    generator = torch.Generator().manual_seed(seed)
    epoch = 0
    while True:
        dataset.set_epoch(epoch)
        loader = DataLoader(dataset, batch_size=min(config.batch_size, len(dataset)), shuffle=True,
                            drop_last=True, generator=generator, collate_fn=_collate, num_workers=config.workers)
        yield from loader
        epoch += 1


def stereo_loss(pred: torch.Tensor, batch: dict, config: TrainConfig, maxdisp: int) -> torch.Tensor:
    if config.supervision == "supervised":
        return supervised_loss(pred, batch["disparity"], batch["valid"], maxdisp)
    if config.supervision == "self":
        return self_supervised_loss(pred, batch["left"], batch["right"], config.smooth_weight)
    raise ValueError(f"unknown supervision {config.supervision!r}; use supervised or self")


def to_device(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


class JsonlLog:
    """Appends one JSON object per line; ``None`` path logs nothing."""

    def __init__(self, path: Path | None, **context):
        self.path, self.context = path, context

    def __call__(self, **record) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a") as fh:
            fh.write(json.dumps({**self.context, **record, "time": round(time.time(), 3)}) + "\n")


def fit(model: torch.nn.Module, predict: Predictor, params: Iterable[torch.nn.Parameter],
        train: Sequence[StereoRecord], val: Sequence[StereoRecord], config: TrainConfig, maxdisp: int,
        device: torch.device, seed: int = 0, logger: JsonlLog | None = None, desc: str = "train",
        progress: bool = True, set_train_mode: Callable[[], None] | None = None) -> dict:
    """Train ``params`` of ``model`` through ``predict(left, right)`` on ``train`` records.

    ``set_train_mode`` puts the model in training mode (default ``model.train()``); growth uses
    it to keep frozen units in eval mode. Returns the last validation metrics and timings.
    """
    logger = logger or JsonlLog(None)
    params = [p for p in params if p.requires_grad]
    if not params:
        raise ValueError("nothing to train: no parameter requires a gradient")
    optimizer = torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, config))
    with_labels = config.supervision == "supervised"
    batches = _batches(train, config, seed, with_labels)
    (set_train_mode or model.train)()
    start, last_val, running = time.perf_counter(), {}, None
    bar = tqdm(range(config.steps), desc=desc, unit="step", disable=not progress, dynamic_ncols=True)
    for step in bar:
        batch = to_device(next(batches), device)
        pred = predict(batch["left"], batch["right"])
        loss = stereo_loss(pred, batch, config, maxdisp)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(params, config.grad_clip)
        optimizer.step()
        scheduler.step()
        value = float(loss.detach())
        running = value if running is None else 0.9 * running + 0.1 * value
        pairs_per_s = (step + 1) * config.batch_size / (time.perf_counter() - start)
        bar.set_postfix(loss=f"{running:.3f}", pairs_s=f"{pairs_per_s:.2f}")
        logger(event="step", step=step, loss=value, grad_norm=float(grad_norm), lr=scheduler.get_last_lr()[0])
        if val and ((step + 1) % config.val_every == 0 or step + 1 == config.steps):
            model.eval()
            last_val = evaluate(predict, val, device, progress=False)
            logger(event="val", step=step, **last_val)
            (set_train_mode or model.train)()
    bar.close()
    return {"val": last_val, "seconds": time.perf_counter() - start, "final_loss": running}


@torch.no_grad()
def evaluate(predict: Predictor, records: Sequence[StereoRecord], device: torch.device,
             progress: bool = True, desc: str = "eval", module: torch.nn.Module | None = None) -> dict:
    """Per-image EPE and D1 (averaged over images) of ``predict`` on full-size ``records``."""
    if module is not None:
        module.eval()
    meter = StereoMeter()
    for record in tqdm(records, desc=desc, unit="pair", disable=not progress, leave=False):
        sample = SceneDataset([record])[0]
        left, right = sample["left"][None].to(device), sample["right"][None].to(device)
        pred = predict(left, right).cpu()
        meter.update(pred, sample["disparity"][None], sample["valid"][None])
    return meter.result()
