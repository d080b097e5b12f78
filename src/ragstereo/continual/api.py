"""The run-shaped commands as functions: ``ragstereo.run(...)`` and ``ragstereo.learn(...)``.

The command line parses its options into these calls and prints what they return; a script calls
them directly::

    import ragstereo
    results = ragstereo.run("rag", preset="smoke", out="runs/try")   # a RunResults
    results.fae.epe, results.bwt.epe                              # the final average error, backward transfer
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import asdict
from pathlib import Path

import torch

from ragstereo.continual.presets import Preset, get_preset
from ragstereo.core.results import RunResults

log = logging.getLogger(__name__)


def _preset(preset: str | Preset, steps: int | None = None) -> Preset:
    from dataclasses import replace

    preset = get_preset(preset) if isinstance(preset, str) else preset
    return preset if steps is None else replace(preset, train=replace(preset.train, steps=steps))


def resolved_run(method: str, preset: Preset, scenes: list[str], *, benchmark: str, seed: int, supervision: str,
                 device: torch.device | str, init="pretrained") -> dict:
    """The settings a run records in its ``config.yaml`` (everything that decides its numbers); ``init`` is
    what ``--init`` names, or the :class:`Initialisation` (or None) it already resolved to."""
    from ragstereo.inference.pretrained import Initialisation, resolve_initialisation

    start = init if isinstance(init, Initialisation) else resolve_initialisation(init or "pretrained", preset.net)
    resolved = {"command": "run", "benchmark": benchmark, "method": method, "preset": preset.name,
                "supervision": supervision, "seed": seed, "device": str(device), "scenes": list(scenes),
                "settings": json.loads(json.dumps(asdict(preset)))}
    if start is not None:
        resolved["init"] = start.describe()
    return resolved


def run_scenes(method: str, preset: Preset, stream: list, out: str | os.PathLike, *, benchmark: str, seed: int = 0,
               supervision: str = "supervised", init: str | None = "pretrained",
               device: torch.device | str = "cpu", tensorboard: bool = False, progress: bool = True) -> RunResults:
    """Learn the scenes of ``stream`` (loaded scenes) in order with ``method`` into the run folder ``out``
    (an interrupted run there is resumed with the same settings); returns its results."""
    from ragstereo.continual.runner import run_stream
    from ragstereo.continual.strategies import StrategyContext, get_strategy
    from ragstereo.core.distributed import is_main
    from ragstereo.data.benchmarks import load_benchmark
    from ragstereo.inference.pretrained import resolve_initialisation
    from ragstereo.train.trainer import JsonlLog

    strategy_cls, out, device = get_strategy(method), Path(out), torch.device(device)
    out.mkdir(parents=True, exist_ok=True)
    start = resolve_initialisation(init or "pretrained", preset.net)  # once, for the config and the strategies
    config = resolved_run(method, preset, [s.name for s in stream], benchmark=benchmark, seed=seed,
                          supervision=supervision, device=device, init=start if start is not None else "scratch")
    proxy = load_benchmark(preset.selfsup.proxy, None, preset.name, seed)[0] if supervision == "self" else None
    mirror = None
    if tensorboard and is_main():
        from ragstereo.core.tensorboard import TensorBoardMirror

        mirror = TensorBoardMirror(out / "tensorboard")
    context = StrategyContext(preset, device, seed, JsonlLog(out / "metrics.jsonl", mirror, method=method),
                              progress=progress and is_main(), supervision=supervision, proxy=proxy,
                              init=start)
    try:
        return run_stream(strategy_cls(context), stream, out, benchmark, preset.name, seed,
                          progress=progress and is_main(), config=config)
    finally:
        if mirror is not None:
            mirror.close()


def run(method: str = "rag", *, benchmark: str = "synthetic-weather", preset: str | Preset = "cpu",
        out: str | os.PathLike | None = None, seed: int = 0, supervision: str = "supervised",
        init: str | None = "pretrained", steps: int | None = None, order: str | None = None,
        data_root: str | os.PathLike | None = None, device: torch.device | str = "cpu",
        progress: bool = True) -> RunResults:
    """``ragstereo run`` as a function: ``method`` (rag, finetune, ewc, icarl, expert-gate, learn-to-grow,
    joint, moe) over the ``benchmark``'s scenes (``order``: a comma-separated scene order) at the
    ``preset`` (a name or a :class:`Preset`; ``steps`` overrides its training steps per scene), from
    ``init`` (pretrained, scratch, or a pretrain folder), into ``out`` (default
    ``runs/<benchmark>-<method>-<preset>``). Returns the run's :class:`RunResults` (FAE, BWT, ARR, ...)."""
    from ragstereo.core.seeds import seed_everything
    from ragstereo.data.benchmarks import load_benchmark, order_stream

    preset = _preset(preset, steps)
    seed_everything(seed)
    stream = order_stream(load_benchmark(benchmark, data_root, preset.name, seed, progress=progress), order)
    out = Path(out) if out is not None else Path("runs") / f"{benchmark}-{method}-{preset.name}"
    log.info("%s on %s (%d scenes), preset %s; run folder %s", method, benchmark, len(stream), preset.name, out)
    return run_scenes(method, preset, stream, out, benchmark=benchmark, seed=seed, supervision=supervision,
                      init=init, device=device, progress=progress)


def learn(model: str | os.PathLike, frames: str | os.PathLike, scene: str, out: str | os.PathLike, *,
          supervision: str = "self", preset: str | Preset | None = None, held_out: float = 0.1, seed: int = 0,
          device: torch.device | str = "cpu") -> dict:
    """``ragstereo learn`` as a function: the continual model in ``model`` (a run folder or its
    ``model/``) learns the new ``scene`` from ``frames`` (a folder with left/ and right/, or a frame
    list) into ``out`` (``out/model``, ``learn.json``); its old scenes are untouched. ``supervision``
    self (no ground truth read) or supervised (the frames' disparities). Returns the summary."""
    from ragstereo.continual.learn import learn_scene
    from ragstereo.core.files import checked_name
    from ragstereo.core.locks import folder_lock
    from ragstereo.inference.streaming import read_frames

    if supervision not in ("self", "supervised", "gt"):
        raise ValueError(f"supervision must be self or supervised, got {supervision!r}")
    checked_name(scene)
    from ragstereo.inference.model import model_folder

    model = model_folder(model)
    read = read_frames(frames)
    with folder_lock(out, "learn folder"):
        return learn_scene(model, read, scene, Path(out), supervision=supervision,
                           preset=_preset(preset) if preset is not None else None, device=torch.device(device),
                           seed=seed, held_out=held_out)
