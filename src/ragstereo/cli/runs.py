"""Continual runs: ``run`` one method over a stream, ``compare`` several, ``report`` one."""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from pathlib import Path

from ragstereo.core.files import write_text
from ragstereo.cli.common import (command, device_option, load_stream, number, preset_option, resolve_device,
                                   scene_name)
from ragstereo.cli.run_settings import DETECTION_BENCHMARK, INIT_HELP, TASK_HELP, apply_config, resolve_preset, run_options
from ragstereo.core.locks import folder_lock
from ragstereo.core.seeds import seed_everything
from ragstereo.tasks.task import task_of


def _run_method(method: str, preset, stream, out: Path, args, device):
    """Run (or resume) one method over ``stream`` into ``out`` (``ragstereo.run``'s body), then its report."""
    from ragstereo.continual.api import run_scenes
    from ragstereo.core.distributed import is_main

    print(f"{method} on {args.benchmark} ({len(stream)} scenes: {', '.join(s.name for s in stream)}), "
          f"preset {args.preset}, {device}; run folder {out}")
    results = run_scenes(method, preset, stream, out, benchmark=args.benchmark, seed=args.seed,
                         supervision=args.supervision, init=getattr(args, "init", None), device=device,
                         tensorboard=getattr(args, "tensorboard", False), progress=is_main())
    if is_main():
        from ragstereo.analysis.report import write_report

        write_report(out)
    return results


def _resolved_run(method: str, preset, stream, args, device) -> dict:
    """The settings a run of ``method`` records in its ``config.yaml`` (what decides its numbers)."""
    from ragstereo.continual.api import resolved_run

    return resolved_run(method, preset, [s.name for s in stream], benchmark=args.benchmark, seed=args.seed,
                        supervision=args.supervision, device=device, init=getattr(args, "init", None))


def _check_reusable(run_dir: Path, resolved: dict, results) -> None:
    """Refuse to reuse the finished run in ``run_dir`` (its ``results``) when its recorded settings are not
    ``resolved`` or it was made by code that computes differently."""
    import yaml

    from ragstereo.continual.runner import check_numerics, differences, finished_numerics

    numerics = finished_numerics(run_dir, results)
    if numerics is not None:
        check_numerics(run_dir, numerics)
    config = run_dir / "config.yaml"
    saved = yaml.safe_load(config.read_text()) if config.is_file() else None
    if not isinstance(saved, dict):
        raise ValueError(f"{run_dir} holds a finished run without its config.yaml; it cannot be checked for "
                         "reuse: choose a new --out")
    changed = [k for k in differences(saved, resolved) if k != "device"]
    if changed:
        shown = ", ".join(changed[:6]) + (f" and {len(changed) - 6} more" if len(changed) > 6 else "")
        raise ValueError(f"{run_dir} holds a finished run with other settings ({shown}); run it with the same "
                         "options or choose a new --out")


def _finished_or_run(method: str, preset, stream, run_dir: Path, args, device):
    """The finished run in ``run_dir`` when its ``config.yaml`` records these settings (its ``results.json``
    and ``config.yaml`` are all that is read: a copy of those two files carries a finished run of a study
    or comparison to another checkout), else the run itself (resumed where it was interrupted)."""
    from ragstereo.analysis.report import load_results, write_report
    from ragstereo.core.distributed import is_main

    done = run_dir / "results.json"
    if not done.is_file():
        return _run_method(method, preset, stream, run_dir, args, device)
    results = load_results(run_dir)
    _check_reusable(run_dir, _resolved_run(method, preset, stream, args, device), results)
    print(f"{method}: reusing {done}")
    if is_main() and not (run_dir / "report.md").is_file():
        write_report(run_dir)
    return results


def _seed_list(args) -> list[tuple[int, Path | None]]:
    """(seed, sub-folder) per run: ``--seeds`` gives each seed ``seed<k>/``; ``--seed`` none (as before)."""
    from ragstereo.core.seeds import parse_seeds

    if getattr(args, "seeds", None) is None:
        return [(args.seed, None)]
    return [(seed, Path(f"seed{seed}")) for seed in parse_seeds(args.seeds)]


@command("run", "learn a benchmark's scenes in order with a continual method and evaluate")(run_options)
def cmd_run(args: argparse.Namespace) -> int:
    from ragstereo.continual.strategies import get_strategy
    from ragstereo.data.benchmarks import order_stream
    from ragstereo.core.results import format_results

    apply_config(args)
    strategy = get_strategy(args.method)  # an unknown method fails before any data is rendered
    preset = resolve_preset(args)
    strategy.check_task(preset.net.task, args.supervision)  # and one that cannot learn the task, before any is written
    seeds = _seed_list(args)
    suffix = ("-self" if args.supervision == "self" else "") + ("" if preset.net.task == "stereo" else f"-{preset.net.task}")
    out = args.out or Path("runs") / f"{args.benchmark}-{args.method}-{args.preset}{suffix}"
    device = resolve_device(args.device, distributed=True)
    folders = []
    for seed, sub in seeds:
        args.seed = seed
        seed_everything(seed)
        stream = order_stream(load_stream(args.benchmark, args.data_root, args.preset, seed), args.order)
        folder = out / sub if sub else out
        print(format_results(_finished_or_run(args.method, preset, stream, folder, args, device)))
        print(f"tables and plots: {folder / 'report.md'}, matrix.png, last_row.png")
        folders.append(folder)
    if len(folders) > 1:
        from ragstereo.core.distributed import is_main
        from ragstereo.analysis.report import compare_runs

        if is_main():
            path = compare_runs(folders, out)
            print(path.read_text().split("\n## Which differences")[0])
            print(f"over seeds: {path}, comparison.json, fae_per_seed.png, last_row.png")
    return 0


def _compare_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--benchmark", help=f"default synthetic-weather ({DETECTION_BENCHMARK} for --task detection)")
    p.add_argument("--methods", default="all", help="all, or a comma-separated list of methods")
    preset_option(p)
    p.add_argument("--out", type=Path, default=Path("runs/compare"), help="one run folder per method inside; "
                   "finished runs are reused, interrupted ones resumed")
    p.add_argument("--data-root", type=Path)
    device_option(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--seeds", help="several seeds, e.g. 0,1,2: each method and seed its own run in "
                   "OUT/<method>/seed<k>/ (each seed renders its own copy of a procedural benchmark); the table "
                   "gives mean ± std and a verdict per pair of methods")
    p.add_argument("--steps", type=number(int, at_least=0, at_most=10 ** 7), help="training iterations per scene (default: the preset's)")
    p.add_argument("--no-sgbm", action="store_true", help="leave out the classical SGBM row")
    p.add_argument("--task", choices=["stereo", "depth", "detection"], help=TASK_HELP)
    p.add_argument("--init", help=INIT_HELP)
    p.add_argument("--supervision", default="supervised", choices=["supervised", "self"])


@command("compare", "run several continual methods on one benchmark and compare them")(_compare_options)
def cmd_compare(args: argparse.Namespace) -> int:
    from ragstereo.continual.strategies import STRATEGIES
    from ragstereo.core.distributed import is_main

    preset = resolve_preset(args)
    task = preset.net.task
    args.benchmark = args.benchmark or (DETECTION_BENCHMARK if task == "detection" else "synthetic-weather")
    methods = ([m for m, cls in STRATEGIES.items() if task in cls.tasks] if args.methods == "all"
               else [m.strip() for m in args.methods.split(",") if m.strip()])
    unknown = [m for m in methods if m not in STRATEGIES]
    if unknown or not methods:
        raise ValueError(f"unknown methods {unknown}; known: {sorted(STRATEGIES)}")
    unable = [m for m in methods if task not in STRATEGIES[m].tasks]
    if unable:
        raise ValueError(f"{', '.join(unable)} cannot learn the {task} task")
    for method in methods:
        STRATEGIES[method].check_task(task, args.supervision)
    device = resolve_device(args.device, distributed=True)
    with folder_lock(args.out, "comparison folder") if is_main() else contextlib.nullcontext():
        return _compare(args, preset, methods, device)


def _compare(args: argparse.Namespace, preset, methods: list[str], device) -> int:
    from ragstereo.core.distributed import is_main
    from ragstereo.analysis.report import write_comparison

    task = preset.net.task
    results, sgbm, runs = [], None, _seed_list(args)
    for seed, sub in runs:
        args.seed = seed
        stream = load_stream(args.benchmark, args.data_root, args.preset, seed)
        for method in methods:
            seed_everything(seed)
            res = _finished_or_run(method, preset, stream, args.out / method / sub if sub else args.out / method,
                                   args, device)
            results.append(res if res.seed is not None else res.replace(seed=seed))
        if sgbm is None and not args.no_sgbm and task_of(task).photometric and is_main():  # the classical row, on
            # the first seed's rendering
            from ragstereo.data.benchmarks import disparity_range

            sgbm = _sgbm_rows(stream, disparity_range(args.benchmark, preset.net.maxdisp), args.out / "sgbm.json")
    seeds = [seed for seed, _ in runs]
    meta = {"benchmark": args.benchmark, "preset": args.preset, "seed": seeds[0] if len(seeds) == 1 else seeds,
            "seeds": seeds, "methods": methods, "supervision": args.supervision, "task": task}
    if not is_main():
        return 0
    path = write_comparison(args.out, results, sgbm, meta)
    print(path.read_text().split("\n\nFAE: mean error")[0])
    print(f"wrote {path}, comparison.json, last_row.png, fae_per_seed.png, matrices.png, pareto.png")
    return 0


def _sgbm_rows(stream, span: int, cache: Path) -> dict:
    """SGBM's error on every scene's test split with the default settings over the benchmark's range ``span``
    (cached beside the comparison, reused while the settings are the same)."""
    from dataclasses import asdict

    from ragstereo.inference.sgbm import SgbmSettings, evaluate_sgbm

    settings = {**asdict(SgbmSettings()), "range": span}
    if cache.is_file():
        saved = json.loads(cache.read_text())
        if saved.get("settings") == settings:
            return saved
    start = time.perf_counter()
    rows = [evaluate_sgbm(scene.test, span) for scene in stream]
    epe, d1 = [r["epe"] for r in rows], [r["d1"] for r in rows]
    data = {"scenes": [s.name for s in stream], "epe": epe, "d1": d1,
            "fae": {"epe": sum(epe) / len(epe), "d1": sum(d1) / len(d1)},
            "seconds": round(time.perf_counter() - start, 2), "settings": settings}
    write_text(cache, json.dumps(data, indent=2))
    return data


def _report_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", type=Path, nargs="+", metavar="RUN", help="finished run folders (holding results.json)")
    p.add_argument("--out", type=Path, help="with several runs (an ablation, seeds): the folder for their "
                   "comparison.md, comparison.json and plots")


@command("report", "tables and plots of one finished run, or a comparison of several")(_report_options)
def cmd_report(args: argparse.Namespace) -> int:
    from ragstereo.analysis.report import compare_runs, write_report

    if len(args.runs) == 1 and args.out is None:
        path = write_report(args.runs[0])
        print(path.read_text().split("\n## Error matrix")[0])
        print(f"wrote {path}, matrix.png, last_row.png")
        return 0
    if args.out is None:
        raise ValueError("several runs are compared into a folder: pass --out")
    with folder_lock(args.out, "comparison folder"):
        path = compare_runs(args.runs, args.out)
    print(path.read_text().split("\n## Error after")[0])
    print(f"wrote {path}, comparison.json, last_row.png, matrices.png, pareto.png")
    return 0


def _learn_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, required=True, help="the run folder (or its model/) of a continual model")
    p.add_argument("--frames", type=Path, required=True, help="the scene's frames: a folder with left/ and right/ "
                   "(and disparity/) or a frame list 'left right [disparity]', as stream reads")
    p.add_argument("--scene", required=True, type=scene_name, help="the new scene's name (1-64 letters, digits "
                   "and . _ + -; it names files)")
    p.add_argument("--out", type=Path, required=True, help="where the grown model goes (OUT/model, learn.json)")
    p.add_argument("--supervision", default="self", choices=["self", "supervised", "gt"], help="self (default): no "
                   "ground truth read, search and growth on the colour-transferred proxy, photometric adaptation; "
                   "supervised (or gt): the frames' disparities")
    preset_option(p, default=None, help="default: the settings the model was run with")
    p.add_argument("--held-out", type=number(above=0), default=0.1, help="share of the frames held out (router "
                   "calibration, evaluation), default 0.1")
    p.add_argument("--seed", type=int, default=0)
    device_option(p)


@command("learn", "learn a new scene from your own frames into a saved continual model (old scenes untouched)")(
    _learn_options)
def cmd_learn(args: argparse.Namespace) -> int:
    from ragstereo.continual.api import learn

    summary = learn(args.model, args.frames, args.scene, args.out, supervision=args.supervision,
                    preset=args.preset, device=resolve_device(args.device), seed=args.seed, held_out=args.held_out)
    print(f"learned {args.scene!r} from {summary['train']} frames ({len(summary['held_out'])} held out) as scene "
          f"{summary['index']}; the model now knows {', '.join(summary['scenes'])}: {args.out / 'model'}")
    held = summary["held_out_eval"]
    if "routed_to_new_scene" in held:
        print(f"the router sends {100 * held['routed_to_new_scene']:.0f} % of the held-out frames to {args.scene!r}")
    if "own_path" in held:
        print(f"held-out EPE {held['own_path']['epe']:.3f} px, D1 {100 * held['own_path']['d1']:.2f} % on its path; "
              f"routed {held['routed']['epe']:.3f} px")
    return 0
