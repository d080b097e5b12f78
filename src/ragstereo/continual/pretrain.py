"""Pretraining on a procedural source (``ragstereo pretrain``; issue: a base that generalises).

Trains, on ``synthetic-flying`` (SceneFlow FlyingThings3D's role) or another of
``PRETRAINING_SOURCES`` (``pairs`` renders a larger copy than the preset's), from scratch or from
an earlier pretraining (``init``: a curriculum), the base network (the base genotype) or, with ``supernet``, the
weight pool: the supernet trained by the sandwich rule, every step on the base genotype's path and
on a random genotype's (at most the search's skip cap per cell), so that every searched genotype
inherits pretrained weights and the base network is the pool's base path (``OUT/base`` is written
from it: one source for every method). Each runs in chunks of ``config.val_every`` steps (at least a twelfth of
the steps); after every chunk
the weights, the steps done and the validation curve are saved (``OUT/<kind>/model``), so an
interrupted run continues from its last chunk with the same learning-rate schedule (Adam's
moments restart at a resume). ``OUT/pretrain.png`` plots the validation EPE against the steps.

A named curriculum (``CURRICULA``, ``ragstereo pretrain --curriculum dots``) runs its stages in
order, each from the one before, the earlier ones into ``OUT/stages/<k>-<source>`` and the last
into ``OUT``, so ``OUT`` is a pretraining folder like any other; it is the same as the stages'
commands run one after another, so a stage's interrupted run continues too.
"""

from __future__ import annotations

import json
import logging
import os
import random
import shutil
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import torch

from ragstereo.core.files import write_text
from ragstereo.core.checkpoint import load_checkpoint, save_checkpoint
from ragstereo.data.benchmarks import (OBJECT_PRETRAINING, PRETRAINING_SOURCES, get_benchmark, load_benchmark,
                                       object_pretraining_source, synthetic_root)
from ragstereo.data.synthetic import RENDER_SIZES, is_complete, write_scenes
from ragstereo.inference.pretrained import Initialisation
from ragstereo.nn.genotype import BASE_GENOTYPE, random_genotype
from ragstereo.nn.network import NetConfig, StereoNet, count_parameters, load_from
from ragstereo.continual.presets import Preset
from ragstereo.core.seeds import derive_seed, seed_everything
from ragstereo.train.trainer import JsonlLog, Trainer, TrainTarget, batch_stream, recalibrate_batchnorm

log = logging.getLogger(__name__)
SOURCE = PRETRAINING_SOURCES[0]  # the default, and the source of manifests older than the field
KINDS = ("base", "supernet")
POOL_PATHS = "genotype"  # a supernet manifest's ``model.paths``: its paths are genotypes (the weight pool)


@dataclass(frozen=True)
class Stage:
    """One stage of a curriculum: its source, whether it trains the supernet too, and its seed's offset
    from the run's (another offset renders other pairs of the same source)."""

    source: str
    supernet: bool = False
    seed_offset: int = 0


# random dots over random planes (only matching explains them), then those planes with dots of their own and a
# camera, then a fresh rendering of that, then the weight pool on it from there; the shipped cpu base goes on
# to the weight pool on those planes painted with photographs (docs/results.md, "The pretrained base")
DOTS_STAGES = (Stage("synthetic-dots"), Stage("synthetic-dots-surfaces"), Stage("synthetic-dots-surfaces", seed_offset=1),
               Stage("synthetic-dots-surfaces", supernet=True, seed_offset=1))
CURRICULA = {"dots": DOTS_STAGES,
             "photos": DOTS_STAGES + (Stage("synthetic-photo-planes", supernet=True, seed_offset=2),)}
CALIBRATION_BATCHES = 25  # training batches that rebuild the base path's BatchNorm statistics at each save


def _sandwich(supernet: StereoNet, seed: int, max_skip: int | None, done: int = 0):
    """The paths of each pretraining step from step ``done`` on: a random genotype's (at most
    ``max_skip`` skips per cell), then the base genotype's, so the pool runs its base path between steps."""
    rng = random.Random(derive_seed(seed, "pretrain", "paths", *([done] if done else [])))

    def paths():
        genotype = random_genotype(rng, max_skip)
        return [lambda: supernet.sample(genotype), lambda: supernet.sample(BASE_GENOTYPE)]

    return paths


def _resume(folder: Path, net: StereoNet, source_name: str, retexture: float = 0.0,
            start: dict | None = None, seed: int | None = None, pairs: int | None = None,
            crop: tuple[int, int] | None = None) -> tuple[int, list]:
    """Steps done and the validation curve of an earlier, interrupted run in ``folder`` (0, [] if none);
    a run of another start, source, retexture share, network, seed, number of pairs or crop is refused
    (``seed``, ``pairs`` and ``crop`` None: not checked; folders written before they were recorded are not either)."""
    if not (folder / "manifest.json").is_file():
        return 0, []
    manifest, tensors = load_checkpoint(folder)
    state = manifest.get("pretrain", {})
    if state.get("init") != start:
        raise ValueError(f"{folder} holds a pretraining that started from {state.get('init') or 'scratch'}, not "
                         f"{start or 'scratch'}; choose a new --out")
    if state.get("source", SOURCE) != source_name:
        raise ValueError(f"{folder} holds a pretraining on {state.get('source')}, not {source_name}; choose a new --out")
    if state.get("retexture", 0.0) != retexture:
        raise ValueError(f"{folder} holds a pretraining with --retexture {state.get('retexture', 0.0)}, not {retexture}; "
                         "choose a new --out")
    for name, mine in (("seed", seed), ("pairs", pairs)):
        if mine is not None and name in state and state[name] != mine:
            raise ValueError(f"{folder} holds a pretraining with --{name} {state[name]}, not {mine}; choose a new --out")
    if crop is not None and "crop" in state and tuple(state["crop"]) != tuple(crop):
        theirs, mine = ("x".join(map(str, c)) for c in (state["crop"], crop))
        raise ValueError(f"{folder} holds a pretraining with --crop {theirs}, not {mine}; choose a new --out")
    changed = NetConfig.from_dict(manifest["model"]["config"]).differences(net.config)
    if changed:
        raise ValueError(f"{folder} holds a pretraining of another network (its {', '.join(changed)} differ); "
                         "choose a new --out")
    net.load_state_dict(tensors)
    return int(state.get("steps_done", 0)), list(state.get("curve", []))


def _save_optimizer(folder: Path, done: int, trainer: Trainer) -> None:
    """The optimizer's state after ``done`` steps, in ``folder/resume-<done>`` (a resume needs it to go on
    bit for bit; a pretraining's networks are read without it)."""
    tensors, data = trainer.optimizer_state()
    save_checkpoint(folder / f"resume-{done}", tensors, {"optimizer": data, "steps_done": done})


def _load_optimizer(folder: Path, done: int, trainer: Trainer) -> None:
    """Restore the optimizer's state of step ``done`` where it was saved (an older folder has none:
    the resume then starts a fresh optimizer, and says so)."""
    if done == 0:
        return
    resume = folder / f"resume-{done}"
    if not (resume / "manifest.json").is_file():
        log.warning("%s has no optimizer state of step %d: the resumed pretraining starts a fresh optimizer and "
                    "will not match an uninterrupted one", folder, done)
        return
    manifest, tensors = load_checkpoint(resume)
    trainer.load_optimizer_state(tensors, manifest["optimizer"])


def _drop_optimizers(folder: Path, keep: int) -> None:
    for old in folder.glob("resume-*"):
        if old.name != f"resume-{keep}" and old.is_dir() and not old.is_symlink():
            shutil.rmtree(old)


def _start(kind: str, init: Initialisation | None) -> tuple[StereoNet | None, dict | None]:
    """The network a ``kind`` pretraining starts from and how its manifest names it (None, None: from
    scratch). Where ``init`` has no weight pool (none, or a supernet of the older kind whose paths were
    not genotypes), the pool starts from its base network: every op of the base genotype on its edge
    (and the stems and head) from there, the other ops from scratch."""
    if init is None:
        return None, None
    folder = init.describe()["folder"]
    if kind == "base":
        return init.base, {"folder": folder, "steps": init.steps["base"]}
    if init.supernet is not None and init.pool:
        return init.supernet, {"folder": folder, "steps": init.steps["supernet"]}
    return init.pool_from_base(), {"folder": folder, "steps": init.steps["base"], "from": "base"}


def _manifest(net: StereoNet, pretrain_state: dict) -> dict:
    return {"model": {"type": "supernet" if net.supernet else "stereonet", "config": net.config.to_dict(),
                      "genotype": None if net.genotype is None else net.genotype.to_dict(), "scenes": ["pretrain"],
                      **({"paths": POOL_PATHS} if net.supernet else {})},
            "pretrain": pretrain_state}


def pretrain_one(kind: str, out: Path, preset: Preset, source, steps: int, seed: int, device: torch.device,
                 progress: bool = True, meta: dict | None = None, source_name: str = SOURCE,
                 init: Initialisation | None = None) -> dict:
    """Pretrain the ``base`` network or the ``supernet`` (the weight pool, which writes ``out/base`` from its
    base path too) for ``steps`` steps on the scene ``source`` (of the benchmark ``source_name``), from
    ``init``'s weights (None: from scratch), resuming in ``out/<kind>``."""
    if kind not in KINDS:
        raise ValueError(f"pretrain kind must be one of {KINDS}, got {kind!r}")
    net = StereoNet(preset.net, supernet=kind == "supernet").to(device)
    folder = out / kind / "model"
    start_net, start = _start(kind, init)
    base_folder = out / "base" / "model"
    if kind == "base" and (base_folder / "manifest.json").is_file() and \
            load_checkpoint(base_folder)[0].get("pretrain", {}).get("from_pool"):
        raise ValueError(f"{base_folder} is the base path of the weight pool in {out / 'supernet'}: continue that "
                         "(leave out --no-supernet) or choose a new --out")
    done, curve = _resume(folder, net, source_name, preset.train.retexture, start, seed, len(source.train),
                          preset.train.crop)
    if done == 0 and start_net is not None:
        load_from(net, start_net)  # a stereo pretraining's into a detector: its head starts fresh
    chunk = max(1, preset.train.val_every, steps // 12)  # about 12 validations: the held-out set is large
    config = replace(preset.train, steps=steps)
    pool = kind == "supernet"
    trainer = Trainer(TrainTarget(net, paths=_sandwich(net, seed, preset.search.max_skip) if pool else None),
                      source.train, config, device=device, seed=derive_seed(seed, "pretrain", kind, done),
                      logger=JsonlLog(out / "metrics.jsonl", kind=kind))
    _load_optimizer(folder.parent, done, trainer)
    with warnings.catch_warnings():  # stepping the schedule without an optimizer step is the point here
        warnings.filterwarnings("ignore", "Detected call of", UserWarning)
        for _ in range(done):  # the schedule goes on where the interrupted run stopped
            trainer.scheduler.step()
    trainer.step = done
    while done < steps:
        # every chunk's data, paths and calibration follow from the seed and the steps done alone, so a
        # run resumed at a chunk's start goes on exactly as the uninterrupted one
        torch.manual_seed(derive_seed(seed, "pretrain", kind, "torch", done))
        trainer.batches = batch_stream(source.train, config, derive_seed(seed, "pretrain", kind, done),
                                       config.supervision == "supervised")
        if pool:
            trainer.target.paths = _sandwich(net, seed, preset.search.max_skip, done)
        calibration = batch_stream(source.train, config, derive_seed(seed, "pretrain", "calibrate", done),
                                   with_labels=False, shard=False)
        n = min(chunk, steps - done)
        trainer.run(n, f"pretrain {kind} {done + n}/{steps}", progress)
        done += n
        if pool:  # the shared modules' statistics mix both paths: rebuild them for the base path
            net.sample(BASE_GENOTYPE)
            recalibrate_batchnorm(net.active_modules(), net, calibration, CALIBRATION_BATCHES, device)
        val = trainer.validate(source.val, f"pretrain {kind}")
        curve.append({"step": done, "val_epe": val["epe"], "val_d1": val["d1"]})
        state = {"kind": kind, "source": source_name, "retexture": preset.train.retexture, "preset": preset.name,
                 "crop": list(preset.train.crop), "seed": seed, "pairs": len(source.train), "steps": steps,
                 "steps_done": done, "init": start, "curve": curve, **(meta or {})}
        _save_optimizer(folder.parent, done, trainer)  # before the weights: a resume finds the state of its step
        save_checkpoint(folder, net.state_dict(), _manifest(net, state))
        if pool:  # the base network is the pool's base path
            base = net.subnet(BASE_GENOTYPE)
            save_checkpoint(base_folder, base.state_dict(), _manifest(base, {**state, "kind": "base",
                                                                                       "from_pool": True}))
        _drop_optimizers(folder.parent, keep=done)
    return {"kind": kind, "steps": steps, "parameters": count_parameters(net), "curve": curve}


def pretrain(out: str | os.PathLike, preset: Preset, steps: int, *, supernet: bool = True, seed: int = 0,
             device: torch.device = torch.device("cpu"), pairs: int | None = None, progress: bool = True,
             meta: dict | None = None, supernet_steps: int | None = None, source_name: str = SOURCE,
             init: Initialisation | None = None) -> dict:
    """Pretrain the base network, or with ``supernet`` the weight pool (for ``supernet_steps``, default
    ``steps``; the base network is its base path), on the procedural benchmark ``source_name`` (one of ``PRETRAINING_SOURCES``) into ``out``, from scratch or
    from ``init`` (an earlier pretraining: a curriculum); returns and writes ``out/pretrain.json``.

    A detector (``preset.net.task`` detection) pretrains on object worlds instead
    (:func:`~ragstereo.data.benchmarks.object_pretraining_source`: ``pairs`` frames of worlds no run's
    benchmark renders), its Feature and Matching Nets from ``init``'s stereo weights and its head fresh."""
    detector = preset.net.task == "detection"
    if detector and source_name not in (SOURCE, OBJECT_PRETRAINING):
        raise ValueError(f"a detector pretrains on {OBJECT_PRETRAINING} worlds, not on {source_name}")
    if preset.net.task == "depth":
        raise ValueError("pretraining is for the stereo and detection tasks")
    source_name = OBJECT_PRETRAINING if detector else source_name
    if source_name not in PRETRAINING_SOURCES + (OBJECT_PRETRAINING,):
        raise ValueError(f"pretraining source must be one of {PRETRAINING_SOURCES}, got {source_name!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if detector:
        source = object_pretraining_source(preset.name, seed, pairs, progress)
    else:
        root = None
        if pairs is not None:  # a larger copy than the preset's, rendered once into the cache
            size = replace(RENDER_SIZES[preset.name], train=pairs)
            root = synthetic_root(source_name, preset.name, seed, pairs)
            specs = get_benchmark(source_name).synthetic
            if not is_complete(root, specs, size, seed):
                write_scenes(root, specs, size, seed, progress=progress)
        source = load_benchmark(source_name, root, preset.name, seed, progress=progress)[0]
    kind = "supernet" if supernet else "base"
    budget = steps if supernet_steps is None or not supernet else supernet_steps
    results = {kind: pretrain_one(kind, out, preset, source, budget, seed, device, progress, meta, source_name, init)}
    summary = {"source": source_name, "task": preset.net.task, "init": None if init is None else init.describe(),
               "retexture": preset.train.retexture, "crop": list(preset.train.crop), "pairs": len(source.train),
               "preset": preset.name, "seed": seed, "runs": results}
    write_text(out / "pretrain.json", json.dumps(summary, indent=2))
    plot_curves(results, out / "pretrain.png", source_name, preset.net.task)
    return summary


def pretrain_curriculum(out: str | os.PathLike, preset: Preset, steps: int, name: str, *, supernet: bool = True,
                        seed: int = 0, init: Initialisation | None = None, meta: dict | None = None,
                        **options) -> dict:
    """Run the curriculum ``name`` (of ``CURRICULA``) into ``out``: each stage a :func:`pretrain` of
    ``steps`` steps (``options``: its ``device``, ``pairs``, ``progress``, ``supernet_steps``) from the
    stage before (the first from ``init``), seeded as its own command would be; ``supernet`` False
    leaves the last stage's supernet out. Returns the last stage's summary with ``curriculum`` added."""
    if name not in CURRICULA:
        raise ValueError(f"curriculum must be one of {tuple(CURRICULA)}, got {name!r}")
    out = Path(out)
    stages, done = CURRICULA[name], []
    for k, stage in enumerate(stages, 1):
        folder = out if k == len(stages) else out / "stages" / f"{k}-{stage.source}"
        stage_seed, with_supernet = seed + stage.seed_offset, supernet and stage.supernet
        log.info("curriculum %s, stage %d/%d: %s, seed %d, %s -> %s", name, k, len(stages), stage.source, stage_seed,
                 "weight pool (the base network its base path)" if with_supernet else "base network", folder)
        seed_everything(stage_seed)  # as the stage's own command seeds before it builds a network
        summary = pretrain(folder, preset, steps, supernet=with_supernet, seed=stage_seed,
                           source_name=stage.source, init=init,
                           meta={**(meta or {}), "curriculum": {"name": name, "stage": k, "stages": len(stages)}},
                           **options)
        done.append({"stage": k, "folder": str(folder), "summary": summary})
        if k < len(stages):
            init = Initialisation(folder, preset.net)
    summary["curriculum"] = {"name": name, "stages": [
        {"stage": d["stage"], "folder": d["folder"], "source": d["summary"]["source"], "seed": d["summary"]["seed"],
         "networks": list(d["summary"]["runs"]), "steps": steps} for d in done]}
    write_text(out / "pretrain.json", json.dumps(summary, indent=2))
    plot_curriculum(done, out / "pretrain.png")
    return summary


def plot_curriculum(stages: list[dict], path: Path) -> None:
    """The validation EPE of every stage's networks against the base network's steps so far (each
    stage's own source's held-out pairs: the curves of two sources are not one scale)."""
    from ragstereo.core.plotting import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    offset = 0
    for stage in stages:
        summary = stage["summary"]
        for kind, r in summary["runs"].items():
            ax.plot([offset + c["step"] for c in r["curve"]], [c["val_epe"] for c in r["curve"]], "o-", ms=3,
                    label=f"{stage['stage']}: {kind} on {summary['source']}")
        offset += next(iter(summary["runs"].values()))["steps"]
    ax.set_xlabel("pretraining step of the curriculum")
    ax.set_ylabel("validation EPE on the stage's source (px)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)


def plot_curves(results: dict, path: Path, source_name: str = SOURCE, task: str = "stereo") -> None:
    from ragstereo.core.plotting import pyplot, save_figure
    from ragstereo.tasks.task import task_of

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.4))
    for kind, r in results.items():
        steps = [c["step"] for c in r["curve"]]
        if task == "detection":  # the AP itself (its moderate objects), higher is better, as KITTI plots it
            ax.plot(steps, [100.0 - c["val_epe"] for c in r["curve"]], "o-", ms=3, label=f"{kind}: AP3D")
            ax.plot(steps, [100.0 * (1.0 - c["val_d1"]) for c in r["curve"]], "s--", ms=3, label=f"{kind}: AP-BEV")
        else:
            ax.plot(steps, [c["val_epe"] for c in r["curve"]], "o-", ms=3, label=kind)
    ax.set_xlabel("pretraining step")
    ax.set_ylabel(f"validation AP at IoU 0.5, moderate (%)\non {source_name}" if task == "detection"
                  else f"validation {task_of(task).metric['epe']} on {source_name}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
