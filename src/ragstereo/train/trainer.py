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
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

import torch
from torch.utils.data import BatchSampler, DataLoader, RandomSampler
from tqdm import tqdm

from ragstereo.train.precision import precision  # noqa: F401 (the phases' autocast; imported from here)
from ragstereo.core.files import open_append
from ragstereo.core import distributed
from ragstereo.data.dataset import SceneDataset, load_record
from ragstereo.data.records import StereoRecord
from ragstereo.data.retexture import retexture
from ragstereo.data.transforms import color_augment, random_crop
from ragstereo.tasks.losses import self_supervised_loss, silog_loss, supervised_loss
from ragstereo.tasks.task import DEPTH, DETECTION, STEREO, task_of
from ragstereo.nn.network import NetConfig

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
    bf16: bool = False           # bfloat16 autocast (CPU or CUDA) for forward and loss, and for evaluation; fp32 weights
    eval_batch: int = 4          # evaluation pairs per forward pass (pairs of one size only); results do not depend on it
    retexture: float = 0.0       # share of labelled training pairs whose images become random dots (data.retexture)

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
        # no draw when off, so the crops of every run without it stay as they were
        if config.retexture > 0 and "disparity" in sample and float(torch.rand(1, generator=generator)) < config.retexture:
            sample = retexture(sample, generator)
        _, h, w = sample["left"].shape
        crop = (min(config.crop[0], h), min(config.crop[1], w))
        sample = random_crop(sample, crop, generator)
        return color_augment(sample, generator) if config.augment else sample
    return transform


def collate(items: list[dict]) -> dict:
    """Samples -> one batch: tensors stacked, everything else (names, scenes) as lists."""
    out = {}
    for key in items[0]:
        values = [it[key] for it in items]
        out[key] = torch.stack(values) if isinstance(values[0], torch.Tensor) else values
    return out


class _RankShare:
    """This rank's share of each global batch (the same global batches on every rank)."""

    def __init__(self, batches: BatchSampler):
        self.batches = batches

    def __iter__(self):
        for batch in self.batches:
            yield batch[distributed.rank()::distributed.world_size()]

    def __len__(self) -> int:
        return len(self.batches)


def batch_stream(records: Sequence[StereoRecord], config: TrainConfig, seed: int, with_labels: bool,
                 shard: bool = True) -> Iterator[dict]:
    """Endless shuffled batches, epoch after epoch, reproducible for a seed.

    Under torch.distributed each rank loads its share of the same global batch of
    ``config.batch_size`` pairs (which must divide evenly), so the averaged gradient is the one
    of the whole batch; ``shard=False`` gives every rank the whole batch (BatchNorm
    recalibration, whose statistics must not depend on the number of processes).
    """
    world = distributed.world_size() if shard else 1
    dataset = SceneDataset(records, make_transform(config), with_labels=with_labels, seed=seed)
    size = min(config.batch_size, len(dataset))
    if size % world:
        raise ValueError(f"batch size {size} does not split over {world} processes")
    generator = torch.Generator().manual_seed(seed)
    epoch = 0
    while True:
        dataset.set_epoch(epoch)
        batches = BatchSampler(RandomSampler(dataset, generator=generator), size, drop_last=True)
        sampler = _RankShare(batches) if shard else batches
        # the loader draws its base seed from the same generator before the sampler draws the order,
        # as DataLoader(shuffle=True, generator=...) does: the batch order of earlier runs is kept
        loader = DataLoader(dataset, batch_sampler=sampler, generator=generator, collate_fn=collate,
                            num_workers=config.workers)
        yield from loader
        epoch += 1


@torch.no_grad()
def recalibrate_batchnorm(modules: Iterable[torch.nn.Module], predict: Predictor, batches: Iterator[dict],
                          steps: int, device: torch.device) -> None:
    """Re-estimate the BatchNorm statistics of ``modules`` on ``steps`` batches through ``predict``.

    Single-path one-shot NAS scores a sampled subnet of a weight-sharing supernet only after its
    BatchNorm statistics were rebuilt for that subnet: the running ones mix every subnet trained
    before it. The statistics are reset and averaged over the batches (momentum None), every other
    module keeps its mode (frozen units stay in eval mode), and the caller's modes are restored.
    """
    norms = [m for module in modules for m in module.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    if steps <= 0 or not norms:
        return
    saved = [(m.momentum, m.training) for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None
        m.train()
    for _ in range(steps):
        batch = to_device(next(batches), device)
        predict(batch["left"], batch["right"])
    for m, (momentum, training) in zip(norms, saved):
        m.momentum = momentum
        m.train(training)


def stereo_loss(pred: torch.Tensor, batch: dict, config: TrainConfig, net: NetConfig) -> torch.Tensor:
    """The training loss of the network ``net`` describes: smooth L1 on disparity (or the
    self-supervised loss), for the depth task the scale-invariant log loss on depth, for detection the
    detection loss with the auxiliary disparity's (:func:`ragstereo.tasks.centres.training_loss`)."""
    if task_of(net) is DETECTION:
        if config.supervision != "supervised":
            raise ValueError("the detection task trains with box labels only (no self-supervised mode)")
        from ragstereo.tasks.centres import training_loss

        return training_loss(pred, batch, net.classes, net.maxdisp)
    if task_of(net) is DEPTH:
        if config.supervision != "supervised":
            raise ValueError("the depth task trains with ground-truth depth only (no self-supervised mode)")
        target, valid = DEPTH.ground_truth(batch)
        return silog_loss(pred, target, valid, net.max_depth)
    if config.supervision == "supervised":
        return supervised_loss(pred, batch["disparity"], batch["valid"], net.maxdisp)
    if config.supervision == "self":
        return self_supervised_loss(pred, batch["left"], batch["right"], config.smooth_weight)
    raise ValueError(f"unknown supervision {config.supervision!r}; use supervised or self")


def make_optimizer(params: list[torch.nn.Parameter], config: TrainConfig) -> torch.optim.Optimizer:
    """Adam; the fused kernel where every parameter allows it (3-4x faster on CPU than the per-tensor loop)."""
    fused = all(p.dtype.is_floating_point and p.device.type in ("cpu", "cuda") for p in params)
    return torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay, fused=fused)


def to_device(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


class JsonlLog:
    """Appends one JSON object per line; ``None`` path logs nothing. ``mirror`` (a
    :class:`~ragstereo.core.tensorboard.TensorBoardMirror`) receives every record too, and the scenes' logs."""

    def __init__(self, path: Path | None, mirror=None, **context):
        self.path, self.context, self.mirror = path, context, mirror

    def __call__(self, **record) -> None:
        if self.path is None or not distributed.is_main():
            return
        record = {**self.context, **record, "time": round(time.time(), 3)}
        with open_append(self.path) as fh:
            fh.write(json.dumps(record) + "\n")
        if self.mirror is not None:
            self.mirror.record(record)

    def scene_log(self, name: str, info: dict) -> None:
        """What a strategy reported of a learned scene (its search and growth logs), for the mirror."""
        if self.mirror is not None and distributed.is_main():
            self.mirror.scene_log(name, info)


class _Phase(torch.nn.Module):
    """The model as one module whose forward is the phase's predictor (what DDP wraps)."""

    def __init__(self, model: torch.nn.Module, predict: Predictor):
        super().__init__()
        self.model, self.predict = model, predict

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return self.predict(left, right)


@dataclass
class TrainTarget:
    """What a trainer trains: the ``params`` of ``model`` (default: all of them) run through
    ``predict(left, right)`` (default: the model itself). ``train_mode`` puts the model in training
    mode (default ``model.train()``; growth uses it to keep frozen units in eval mode). The
    loss (and its disparity or depth range) is the model's own (``model.config``). ``paths``, where
    given, is called at every step and returns the calls that switch the model to each path the step
    trains (a supernet's sandwich rule): the step's gradient is the mean of their losses' gradients."""

    model: torch.nn.Module
    predict: Predictor | None = None
    params: Iterable[torch.nn.Parameter] | None = None
    train_mode: Callable[[], None] | None = None
    paths: Callable[[], Sequence[Callable[[], None]]] | None = None

    def __post_init__(self):
        self.predict = self.predict or self.model
        self.params = [p for p in (self.model.parameters() if self.params is None else self.params)
                       if p.requires_grad]
        self.train_mode = self.train_mode or self.model.train
        if not self.params:
            raise ValueError("nothing to train: no parameter requires a gradient")

    @property
    def net(self) -> NetConfig:
        return self.model.config


class Trainer:
    """Trains a :class:`TrainTarget` on ``train`` records.

    One optimizer, schedule and shuffled batch stream for the whole life of the trainer, so a
    phase may run in several chunks (the searches train one "epoch" per sampled architecture).
    ``total_steps`` sets the schedule's length (default ``config.steps``). ``extra_loss(batch,
    pred)`` is added to the stereo loss of every step: the baselines' penalties (EWC) and
    distillation terms (iCaRL, Expert Gate) go there.
    """

    def __init__(self, target: TrainTarget, train: Sequence[StereoRecord], config: TrainConfig, *,
                 device: torch.device, seed: int = 0, logger: JsonlLog | None = None, total_steps: int | None = None,
                 extra_loss: Callable[[dict, torch.Tensor], torch.Tensor] | None = None):
        self.target, self.config, self.device = target, config, device
        self.model, self.predict, self.params = target.model, target.predict, target.params
        schedule = replace(config, steps=total_steps or config.steps)
        self.optimizer = make_optimizer(self.params, config)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimizer, lambda s: lr_factor(s, schedule))
        self.batches = batch_stream(train, config, seed, config.supervision == "supervised")
        self.logger = logger or JsonlLog(None)
        self.step, self.running = 0, None
        self.extra_loss = extra_loss
        self.phase = distributed.wrap(_Phase(self.model, self.predict), device)  # DDP when distributed, per phase

    def run(self, steps: int, desc: str = "train", progress: bool = True, val: Sequence[StereoRecord] = (),
            val_every: int | None = None) -> dict:
        """Train ``steps`` more iterations; validate on ``val`` every ``val_every`` and at the end."""
        start, last_val = time.perf_counter(), {}
        self.target.train_mode()
        bar = tqdm(range(steps), desc=desc, unit="step", disable=not progress or not distributed.is_main(),
                   dynamic_ncols=True, leave=False)
        for i in bar:
            batch = to_device(next(self.batches), self.device)
            paths = self.target.paths() if self.target.paths is not None else [None]
            self.optimizer.zero_grad(set_to_none=True)
            value = 0.0
            for choose in paths:  # one path unless the target trains several per step (the sandwich rule)
                if choose is not None:
                    choose()
                with precision(self.device, self.config.bf16):
                    pred = self.phase(batch["left"], batch["right"])
                    loss = stereo_loss(pred.float(), batch, self.config, self.target.net)
                    if self.extra_loss is not None:
                        loss = loss + self.extra_loss(batch, pred)
                (loss / len(paths)).backward()
                value += float(loss.detach()) / len(paths)
            grad_norm = torch.nn.utils.clip_grad_norm_(self.params, self.config.grad_clip)
            self.optimizer.step()
            self.scheduler.step()
            self.running = value if self.running is None else 0.9 * self.running + 0.1 * value
            pairs_per_s = (i + 1) * self.config.batch_size / (time.perf_counter() - start)
            bar.set_postfix(loss=f"{self.running:.3f}", pairs_s=f"{pairs_per_s:.2f}")
            self.logger(event="step", phase=desc, step=self.step, loss=value, grad_norm=float(grad_norm),
                        lr=self.scheduler.get_last_lr()[0])
            self.step += 1
            if val and val_every and (i + 1) % val_every == 0 and i + 1 < steps:
                last_val = self.validate(val, desc)
        bar.close()
        distributed.broadcast_state(self.model)  # BatchNorm statistics of the last step differ per rank
        if val:
            last_val = self.validate(val, desc)
        return {"val": last_val, "seconds": time.perf_counter() - start, "final_loss": self.running}

    def optimizer_state(self) -> tuple[dict[str, torch.Tensor], dict]:
        """The optimizer's state as flat tensors (``<param index>.<key>``) and plain data (its groups)."""
        state = self.optimizer.state_dict()
        tensors = {f"{i}.{k}": v for i, entry in state["state"].items() for k, v in entry.items()}
        return tensors, {"param_groups": state["param_groups"]}

    def load_optimizer_state(self, tensors: dict[str, torch.Tensor], data: dict) -> None:
        """Restore what :meth:`optimizer_state` gave (the schedule is the caller's: it steps it)."""
        params = [p for group in self.optimizer.param_groups for p in group["params"]]
        state: dict[int, dict] = {}
        for key, value in tensors.items():
            index, name = key.split(".", 1)
            param = params[int(index)]
            if value.shape == param.shape:  # in the parameter's memory layout (channels-last 3-D convolutions):
                value = torch.empty_like(param, dtype=value.dtype).copy_(value)  # the fused step reads them alike
            state.setdefault(int(index), {})[name] = value.to(self.device)
        self.optimizer.load_state_dict({"state": state, "param_groups": data["param_groups"]})

    def validate(self, records: Sequence[StereoRecord], desc: str = "val") -> dict:
        self.model.eval()
        result = evaluate(self.predict, records, self.device, progress=False, bf16=self.config.bf16,
                          batch_size=self.config.eval_batch, net=self.target.net)
        self.logger(event="val", phase=desc, step=self.step, **result)
        self.target.train_mode()
        return result


def fit(target: TrainTarget, train: Sequence[StereoRecord], val: Sequence[StereoRecord], config: TrainConfig, *,
        device: torch.device, seed: int = 0, logger: JsonlLog | None = None, desc: str = "train",
        progress: bool = True, extra_loss: Callable[[dict, torch.Tensor], torch.Tensor] | None = None) -> dict:
    """Train for ``config.steps`` iterations, validating every ``config.val_every``; see :class:`Trainer`."""
    trainer = Trainer(target, train, config, device=device, seed=seed, logger=logger, extra_loss=extra_loss)
    return trainer.run(config.steps, desc, progress, val, config.val_every)


def eval_batches(records: Sequence[StereoRecord], batch_size: int) -> Iterator[dict]:
    """Full-size samples of ``records`` stacked ``batch_size`` at a time, in order; a batch holds
    pairs of one size only (it closes early where the size changes)."""
    pending: list[dict] = []
    for record in records:
        sample = load_record(record)
        if pending and (len(pending) == batch_size or sample["left"].shape != pending[0]["left"].shape):
            yield collate(pending)
            pending = []
        pending.append(sample)
    if pending:
        yield collate(pending)


@torch.no_grad()
def evaluate(predict: Predictor, records: Sequence[StereoRecord], device: torch.device,
             progress: bool = True, desc: str = "eval", module: torch.nn.Module | None = None,
             bf16: bool = False, batch_size: int = 1, net: NetConfig | None = None, meters: Sequence = ()) -> dict:
    """Per-image EPE and D1 (averaged over images) of ``predict`` on full-size ``records``
    (``bf16``: under bfloat16 autocast; ``batch_size`` pairs of one size per forward pass). For a
    depth network (``net``, default ``module.config``) the depth metrics of
    :class:`~ragstereo.tasks.metrics.DepthMeter`, whose ``epe`` and ``d1`` are RMSE and 1 - delta1.
    Each of ``meters`` (a :class:`~ragstereo.tasks.metrics.BandMeter`, say) sees every prediction too.

    Under torch.distributed each rank evaluates its share and the per-image metrics are gathered,
    so every rank returns the same result.
    """
    if module is not None:
        module.eval()
    net = net or (module.config if module is not None else None)
    task = STEREO if net is None else task_of(net)
    meter = task.meter(net)
    quiet = not progress or not distributed.is_main()
    records = distributed.shard(records)
    with tqdm(total=len(records), desc=desc, unit="pair", disable=quiet, leave=False) as bar:
        for batch in eval_batches(records, batch_size):
            with precision(device, bf16):
                pred = predict(batch["left"].to(device), batch["right"].to(device)).float().cpu()
            truth = task.ground_truth(batch)
            for m in (meter, *meters):
                m.update(pred, *truth)
            bar.update(len(pred))
    return meter.gathered().result()
