"""The continual runner: learn the scenes of a stream in order, evaluate every scene seen so far
after each one, and write the run folder.

Run folder: ``config.yaml`` (resolved settings), ``metrics.jsonl`` (every step and validation),
``scenes/<i>-<name>.json`` (what the strategy reports of each scene: RAG's search and growth
logs, the path and the reused layers), ``model/`` (checkpoint after every scene; its manifest
also holds the result rows so far, so the two can never disagree), ``results.json`` at the end. A run started again on the same folder
continues after the last completed scene; since every scene's randomness is seeded from the run
seed and the scene's index alone (``seeds.derive_seed``), the results equal those of an uninterrupted run.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
from dataclasses import asdict
from pathlib import Path

import torch

from ragstereo.core.files import checked_name, make_folder, write_text
from ragstereo.tasks.task import task_of
from ragstereo.core import distributed
from ragstereo.core.checkpoint import load_checkpoint, save_checkpoint
from ragstereo.continual.evaluation import evaluate_seen, routing_summary
from ragstereo.continual.strategies.base import Strategy
from ragstereo.data.benchmarks import TaskStream
from ragstereo.core.locks import folder_lock
from ragstereo.tasks.metrics import average_reuse_rate, backward_transfer, final_average_error
from ragstereo.core.results import Errors, Params, RouterResult, Routing, RunResults
from ragstereo.core.seeds import derive_seed
from ragstereo.core.timing import Clock, run_totals

log = logging.getLogger(__name__)


def _matrix(rows: list[list[float]], n: int) -> list[list[float]]:
    return [row + [math.nan] * (n - len(row)) for row in rows]


def score_matrices(rows: list[list[dict]], n: int, keys) -> dict[str, list[list[float]]]:
    """Per metric of ``keys`` (a task's further scores) its matrix, from each row's per-scene metric dicts
    (NaN where not evaluated)."""
    return {key: _matrix([[scores.get(key, math.nan) for scores in row] for row in rows], n) for key in keys}


def summarise(benchmark: str, method: str, preset: str, scenes: list[str], epe: list[list[float]],
              d1: list[list[float]], params: dict, seconds: dict, routed: dict | None = None,
              continual: bool = True, **extra) -> RunResults:
    """The run's :class:`~ragstereo.core.results.RunResults` from its rows (``extra``: supervision, seed,
    environment).

    ``routed`` maps each router's name to its rows (``epe``, ``d1``) and its ``confusion`` after
    the last scene; ``routing`` then holds, per router, the accuracy (overall and per scene), the
    confusion and the routed matrices with their FAE, and on top the first router's accuracy and
    confusion (the one the strategy predicts with). A method that is not ``continual`` (it saw
    every scene at once) has no backward transfer: ``bwt`` is None.
    """
    n = len(scenes)
    epe_m, d1_m = _matrix(epe, n), _matrix(d1, n)
    routing = None
    if routed:
        per_router = {}
        for name, rows in routed.items():
            r_epe, r_d1 = _matrix(rows["epe"], n), _matrix(rows["d1"], n)
            per_router[name] = RouterResult(**routing_summary(rows["confusion"]), epe=r_epe, d1=r_d1,
                                            fae=Errors(final_average_error(r_epe), final_average_error(r_d1)))
        first = next(iter(per_router.values()))
        routing = Routing(first.accuracy, first.confusion, per_router)
    return RunResults(
        benchmark=benchmark, method=method, preset=preset, scenes=scenes, epe=epe_m, d1=d1_m,
        fae=Errors(final_average_error(epe_m), final_average_error(d1_m)),
        bwt=Errors(backward_transfer(epe_m), backward_transfer(d1_m)) if continual else None,
        arr=average_reuse_rate(params["reused"], params["per_scene"]),
        params=Params(params["total"], params["per_scene"], params["reused"]),
        routing=routing, seconds=seconds, **{"metric": task_of(extra.get("task", "stereo")).metric, **extra})


def _write_json(path: Path, data: dict) -> None:
    if not distributed.is_main():
        return
    write_text(path, json.dumps(data, indent=2))


# Bumped by every change that alters what a run computes for the same settings and seed (1: the first
# scheme; 2: the seed scheme of ``seeds.derive_seed``; 3: evaluation folds BatchNorm into the convolutions,
# the same function rounded differently, which can move a growth or guard comparison). A run is resumed
# only by the same version, so no run mixes scenes learned by two versions of the code.
NUMERICS = 3


def run_stream(strategy: Strategy, stream: TaskStream, out: Path, benchmark: str, preset: str,
               seed: int = 0, progress: bool = True, stop_after: int | None = None,
               config: dict | None = None) -> dict | None:
    """Learn ``stream`` with ``strategy``, resuming from ``out/model`` when it holds an earlier part.

    The run holds ``out``'s lock for its life (a second process on the folder fails at once). A
    resume must have the same scenes, method, seed and the same resolved settings (the strategy's
    preset with every override); ``config`` (the command line's view of them) is written to
    ``out/config.yaml`` once that check has passed. ``stop_after`` ends the run after that many
    scenes (for tests of resuming); then no ``results.json`` is written and None is returned.
    """
    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out) if distributed.is_main() else contextlib.nullcontext():
        return _run_locked(strategy, stream, out, benchmark, preset, seed, progress, stop_after, config)


def resolved_settings(strategy: Strategy, benchmark: str, preset: str) -> dict:
    """Everything that decides a run's numbers besides its seed, as plain data."""
    resolved = {"benchmark": benchmark, "preset": preset, "supervision": strategy.context.supervision,
                "settings": json.loads(json.dumps(asdict(strategy.context.preset)))}
    if strategy.context.init is not None:  # only then: runs from scratch resume as they always did
        resolved["init"] = strategy.context.init.describe()
    return resolved


RECORDED_LATER = ("init.weights",)  # what runs record since a later version: an older record's lack is no difference


def differences(saved, now, prefix: str = "") -> list[str]:
    """Dotted keys where two plain-data trees differ. A setting that ``saved`` lacks and ``now`` holds at
    its default (added to the code after ``saved`` was written), or a key of :data:`RECORDED_LATER`, is
    no difference."""
    from ragstereo.continual.presets import added_at_default

    if isinstance(saved, dict) and isinstance(now, dict):
        keys = sorted(set(saved) | set(now))
        return [d for k in keys if not (k not in saved and (added_at_default(f"{prefix}{k}", now[k])
                                                           or f"{prefix}{k}" in RECORDED_LATER))
                for d in differences(saved.get(k), now.get(k), f"{prefix}{k}.")]
    return [] if saved == now else [prefix.rstrip(".")]


def check_numerics(out: Path, numerics: int) -> None:
    """Refuse to go on with (or reuse) the run in ``out`` made by code of another :data:`NUMERICS`."""
    if numerics != NUMERICS:
        raise ValueError(f"{out} holds a run started by a ragstereo that computes differently (numerics version "
                         f"{numerics}, this one {NUMERICS}); finish it with that version or choose a new --out")


def finished_numerics(out: Path, results: RunResults) -> int | None:
    """The :data:`NUMERICS` the finished run in ``out`` (its ``results``) was made with: its ``results.json``
    records it, or else its checkpoint does; None for a carried ``results.json`` of before it was recorded there."""
    recorded = (results.environment or {}).get("numerics")
    if recorded is None and (out / "model" / "manifest.json").is_file():
        recorded = json.loads((out / "model" / "manifest.json").read_text()).get("run", {}).get("numerics", 1)
    return recorded


def _check_resume(out: Path, run: dict, strategy: Strategy, names: list[str], seed: int, settings: dict) -> None:
    if run.get("scenes") != names or run.get("method") != strategy.name or run.get("seed") != seed:
        raise ValueError(f"{out} holds a run of another stream, method or seed; choose a new --out")
    check_numerics(out, run.get("numerics", 1))
    if "settings" not in run:  # written before settings were recorded: only supervision to compare
        if run.get("supervision", "supervised") != settings["supervision"]:
            raise ValueError(f"{out} holds a run of another supervision; choose a new --out")
        return
    changed = differences(run["settings"], settings)
    if changed:
        shown = ", ".join(changed[:6]) + (f" and {len(changed) - 6} more" if len(changed) > 6 else "")
        raise ValueError(f"{out} holds a run with other settings ({shown}); resume it with the same options "
                         "or choose a new --out")


def _run_locked(strategy, stream, out, benchmark, preset, seed, progress, stop_after, config):
    started_with = environment()  # the code that starts the run, not what the checkout holds when it ends
    names = [s.name for s in stream]
    settings = resolved_settings(strategy, benchmark, preset)
    task = strategy.context.preset.net.task
    keys = task_of(task).scores
    epe, d1, seconds, routed = [], [], {"learn": [], "evaluate": [], "cpu": [], "steal": []}, {}
    scores: list[list[dict]] = []  # depth and detection: every metric of each row's scenes
    done = 0
    if (out / "model" / "manifest.json").is_file():
        manifest, tensors = load_checkpoint(out / "model")
        run = manifest.get("run", {})
        _check_resume(out, run, strategy, names, seed, settings)
        strategy.load_state(manifest["model"], tensors)
        epe, d1, seconds, done = run["epe"], run["d1"], run["seconds"], run["completed"]
        scores = run.get("scores", [])
        routed = run.get("routed", {})
        log.info("resuming %s after %d of %d scenes", out, done, len(stream))
    if config is not None and distributed.is_main():
        import yaml

        write_text(out / "config.yaml", yaml.safe_dump(config, sort_keys=False))
    strategy.begin(stream)
    for i in range(done, len(stream)):
        if stop_after is not None and i >= stop_after:
            return None
        scene = stream[i]
        torch.manual_seed(derive_seed(seed, i, "global"))
        clock = Clock()
        info = strategy.learn(scene, i) or {}
        seconds["learn"].append(clock.read()["wall"])
        if distributed.is_main():
            make_folder(out / "scenes", out)
        _write_json(out / "scenes" / f"{i}-{checked_name(scene.name)}.json", info)  # search and growth logs, path
        strategy.context.logger.scene_log(scene.name, info)
        rows = _evaluate_scene(strategy, stream, i, progress, clock, seconds)
        epe.append(rows["epe"])
        d1.append(rows["d1"])
        if keys:
            scores.append(rows.get("scores") or [{} for _ in rows["d1"]])
        _append_routed(routed, rows["routers"])
        strategy.context.logger(event="scene", scene=scene.name, index=i, epe=rows["epe"], d1=rows["d1"],
                                path=info.get("path"), reused_layers=info.get("reused_layers"))
        description, tensors = strategy.state()
        run = {"scenes": names, "method": strategy.name, "seed": seed, "benchmark": benchmark, "preset": preset,
               "completed": i + 1, "epe": epe, "d1": d1, "seconds": seconds, "routed": routed,
               "supervision": strategy.context.supervision, "settings": settings, "numerics": NUMERICS}
        if keys:
            run["scores"] = scores
        if distributed.is_main():
            save_checkpoint(out / "model", tensors, {"model": description, "run": run})
        distributed.barrier()
    seconds = dict(seconds, **run_totals(seconds))
    results = summarise(benchmark, strategy.name, preset, names, epe, d1, strategy.parameter_counts(), seconds,
                        routed, continual=not strategy.sees_all_scenes, supervision=strategy.context.supervision,
                        seed=seed, environment=started_with, task=task,
                        **{key: score_matrices(scores, len(names), keys) if task == key else None
                           for key in ("depth", "detection")})
    if distributed.is_main():
        results.write(out / "results.json")
    return results


def _append_routed(routed: dict, rows: dict) -> None:
    """Add one row of each router's errors (and its latest confusion matrix) to ``routed``."""
    for name, res in rows.items():
        mine = routed.setdefault(name, {"epe": [], "d1": []})
        mine["epe"].append(res["epe"])
        mine["d1"].append(res["d1"])
        mine["confusion"] = res["confusion"]


def _evaluate_scene(strategy, stream, i: int, progress: bool, clock: Clock, seconds: dict) -> dict:
    """The row of the matrices after scene ``i`` (NaN while a joint strategy has not trained yet),
    with the evaluation's wall time and the scene's CPU time and steal share added to ``seconds``."""
    evaluation = Clock()
    if strategy.sees_all_scenes and i < len(stream) - 1:  # trains at the end: nothing to evaluate yet
        rows = {"epe": [math.nan] * (i + 1), "d1": [math.nan] * (i + 1), "routers": {}}
    else:
        rows = evaluate_seen(strategy, stream, i, progress)
    seconds["evaluate"].append(evaluation.read()["wall"])
    spent = clock.read()
    seconds.setdefault("cpu", []).append(spent["cpu"])
    seconds.setdefault("steal", []).append(spent["steal"])
    return rows


def environment() -> dict:
    """What tells runs of the same seed apart: the thread count, torch, and the code's commit (None
    outside a git checkout, with ``dirty`` when it has uncommitted changes)."""
    import subprocess

    from ragstereo import __version__

    commit, dirty = None, None
    source = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=source, capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip() or None
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=source,
                                    capture_output=True, text=True, timeout=10, check=True).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        pass
    return {"threads": torch.get_num_threads(), "torch": torch.__version__, "ragstereo": __version__,
            "commit": commit, "dirty": dirty, "numerics": NUMERICS}
