"""Learn a user's own scene into a saved continual model (``ragstereo learn``).

The model folder of a ``ragstereo run`` holds its method and settings beside the weights, so the
same strategy is rebuilt, loaded, and asked to learn one more scene: the frames the user recorded
(the folders and lists ``stream`` reads). With ``supervision="self"`` (the default) no ground
truth of the frames is read: RAG searches and grows on the colour-transferred proxy and adapts
its new units with the photometric loss, as in self-supervised runs; with ``"supervised"`` every frame
needs a disparity. A seeded share of the frames is held out: it calibrates the router (and is
evaluated where it has ground truth); the split and its seed go into the manifest. The old
scenes' units are frozen, so their paths are bit-identical afterwards (RAG, Learn to Grow,
Expert Gate; fine-tuning, EWC and iCaRL change their one network, as their methods do).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch

from ragstereo.core.files import checked_name, write_text
from ragstereo.core.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from ragstereo.continual.strategies import StrategyContext, get_strategy
from ragstereo.data.benchmarks import Scene, load_benchmark
from ragstereo.data.records import StereoRecord, seeded_split
from ragstereo.inference.model import load_model, model_scenes
from ragstereo.continual.presets import Preset, preset_from_dict
from ragstereo.train.trainer import JsonlLog, evaluate

SUPERVISIONS = ("self", "supervised")  # as run names them ("gt", the older name, is read as supervised)


def frames_scene(frames, name: str, supervision: str, held_out: float, seed: int) -> Scene:
    """A scene of the user's frames: ``held_out`` of them (at least one) split off with ``seed``."""
    supervision = "supervised" if supervision == "gt" else supervision
    if supervision not in SUPERVISIONS:
        raise ValueError(f"supervision must be one of {SUPERVISIONS}, got {supervision!r}")
    if not 0.0 < held_out < 1.0:
        raise ValueError(f"--held-out must be a share between 0 and 1, got {held_out}")
    if len(frames) < 2:
        raise ValueError(f"learning a scene needs at least 2 frames (some are held out), got {len(frames)}")
    if supervision == "supervised" and any(f.disparity is None for f in frames):
        missing = next(f.name for f in frames if f.disparity is None)
        raise ValueError(f"--supervision supervised needs a disparity for every frame; frame {missing} has none")
    records = [StereoRecord(f.left, f.right, f.disparity, name, "kitti") for f in frames]
    train, val = seeded_split(records, 1.0 - held_out, seed, name)
    return Scene(name, train, val, list(val), meta={"split_seed": seed, "held_out": [str(r.left) for r in val]})


def _strategy(manifest: dict, tensors: dict, model_dir, preset: Preset | None, device, seed: int, logger,
              supervision: str, progress: bool):
    run = manifest.get("run")
    if not isinstance(run, dict) or "method" not in run or "settings" not in run:
        raise CheckpointError(f"{model_dir}: learn needs a model written by ragstereo run (it names its method "
                              "and settings)")
    cls = get_strategy(run["method"])
    if cls.sees_all_scenes:
        raise ValueError(f"{run['method']} trains once on every scene together; it cannot learn one more")
    saved = run["settings"]  # the runner's resolved settings: benchmark, preset, supervision, the preset's fields
    preset = preset or preset_from_dict(saved.get("settings", saved) if isinstance(saved, dict) else saved)
    proxy = None
    if supervision == "self":
        proxy = load_benchmark(preset.selfsup.proxy, None, preset.name, seed, progress=progress)[0]
    context = StrategyContext(preset, device, seed, logger, progress=progress,
                              supervision="self" if supervision == "self" else "supervised", proxy=proxy)
    strategy = cls(context)
    strategy.load_state(manifest["model"], tensors)
    return strategy, run


def learn_scene(model_dir: str | os.PathLike, frames, name: str, out: str | os.PathLike, *,
                supervision: str = "self", preset: Preset | None = None, device: torch.device = torch.device("cpu"),
                seed: int = 0, held_out: float = 0.1, progress: bool = True) -> dict:
    """Add scene ``name`` learned from ``frames`` to the model in ``model_dir``; the result goes to
    ``out/model`` (the input folder is never written). Returns the summary also written to
    ``out/learn.json``."""
    out = Path(out)
    supervision = "supervised" if supervision == "gt" else supervision
    if (out / "model" / "manifest.json").is_file():
        raise FileExistsError(f"{out / 'model'} holds a model already; choose a new --out")
    manifest, tensors = load_checkpoint(model_dir)
    if manifest.get("run", {}).get("settings", {}).get("settings", {}).get("net", {}).get("task", "stereo") != "stereo":
        raise ValueError(f"{model_dir} is a depth model; learn adds scenes to stereo models")
    if name in model_scenes(manifest):
        raise ValueError(f"the model knows a scene {name!r} already; its scenes: {', '.join(model_scenes(manifest))}")
    scene = frames_scene(frames, name, supervision, held_out, seed)
    out.mkdir(parents=True, exist_ok=True)
    strategy, run = _strategy(manifest, tensors, model_dir, preset, device, seed,
                              JsonlLog(out / "metrics.jsonl", method=run_method(manifest)), supervision, progress)
    index = len(strategy.scenes)
    torch.manual_seed(strategy.seed_of(index, "global"))
    info = strategy.learn(scene, index) or {}
    description, new_tensors = strategy.state()
    learned = {"scene": name, "index": index, "frames": len(frames), "train": len(scene.train),
               "held_out": scene.meta["held_out"], "split_seed": seed, "supervision": supervision,
               "from": str(Path(model_dir).resolve())}
    new_run = {k: run[k] for k in ("method", "benchmark", "preset", "seed", "settings", "supervision") if k in run}
    new_run["learned"] = list(run.get("learned", [])) + [learned]
    save_checkpoint(out / "model", new_tensors, {"model": description, "run": new_run})
    write_text(out / "scenes" / f"{index}-{checked_name(name)}.json", json.dumps(info, indent=2, default=str), root=out)
    summary = {**learned, "scenes": model_scenes({"model": description}), "held_out_eval": _held_out(out, scene,
                                                                                                     index, device)}
    write_text(out / "learn.json", json.dumps(summary, indent=2))
    return summary


def run_method(manifest: dict) -> str | None:
    run = manifest.get("run")
    return run.get("method") if isinstance(run, dict) else None


def _held_out(out: Path, scene: Scene, index: int, device) -> dict:
    """On the held-out frames: the share the router sends to the new scene, and EPE / D1 where they
    have ground truth (on the new scene's path, and routed). Read back from ``out``: the figures are
    those of the model as saved."""
    model, _ = load_model(out / "model", device)
    result = {"pairs": len(scene.test)}
    if model.routed:  # where the router sends the held-out frames
        from ragstereo.data.dataset import load_record

        with torch.no_grad():
            chosen = [int(model.route(load_record(r, with_labels=False)["left"][None].to(device)).scene[0])
                      for r in scene.test]
        result["routed_to_new_scene"] = sum(c == index for c in chosen) / len(chosen)
    labelled = [r for r in scene.test if r.disparity is not None]
    if labelled:
        scene_arg = index if model.per_scene_paths else None
        result["own_path"] = evaluate(lambda l, r: model(l, r, scene_arg), labelled, device, progress=False)
        result["routed"] = evaluate(model, labelled, device, progress=False) if model.routed else result["own_path"]
    return result
