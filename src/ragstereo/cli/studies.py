"""``ragstereo study NAME``: one of the paper's studies, each variant a ``ragstereo run``."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from ragstereo.core.files import write_text
from ragstereo.core.locks import folder_lock
from ragstereo.cli.common import STUDY_NAMES, command, device_option, number, preset_option


def _study_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", nargs="?", choices=STUDY_NAMES, metavar="NAME", help=", ".join(STUDY_NAMES))
    p.add_argument("--list", action="store_true", help="describe every study and exit")
    p.add_argument("--benchmark", default="synthetic-weather")
    preset_option(p)
    p.add_argument("--seeds", help="e.g. 0,1,2: every variant at each seed (OUT/<variant>/seed<k>/); "
                   "default: seed 0 in OUT/<variant>/")
    p.add_argument("--out", type=Path, help="default runs/study-<name>-<benchmark>-<preset>; finished variants "
                   "are reused, interrupted ones resumed")
    p.add_argument("--data-root", type=Path)
    device_option(p)
    p.add_argument("--steps", type=number(int, at_least=0, at_most=10 ** 7), help="training iterations per scene for every variant")
    p.add_argument("--supervision", default="supervised", choices=["supervised", "self"])
    p.add_argument("--run-options", default="", metavar="OPTIONS", help="further options of run for every "
                   "variant, in one quoted string (e.g. '--guard-steps 0'); a variant's own flags come after them")


def _run_variant(variant, args, out: Path) -> list:
    """``ragstereo run`` with the variant's flags into ``OUT/<variant>/``; its results per seed."""
    from ragstereo.cli import build_parser
    from ragstereo.cli.runs import cmd_run
    from ragstereo.core.results import RunResults
    from ragstereo.core.seeds import parse_seeds
    from ragstereo.analysis.studies import run_folders

    argv = ["run", "--benchmark", args.benchmark, "--preset", args.preset, "--device", args.device,
            "--supervision", args.supervision, "--out", str(out / variant.name),
            *shlex.split(getattr(args, "run_options", "")), *variant.flags]
    argv += ["--seeds", args.seeds] if args.seeds else ["--seed", "0"]
    if args.data_root is not None:
        argv += ["--data-root", str(args.data_root)]
    if args.steps is not None:
        argv += ["--steps", str(args.steps)]
    print(f"\n== study variant {variant.name}: ragstereo {' '.join(argv)}")
    if cmd_run(build_parser().parse_args(argv)) != 0:
        raise RuntimeError(f"variant {variant.name} failed")
    return [RunResults.read(d) for d in run_folders(out, variant, parse_seeds(args.seeds) if args.seeds else None)]


def _frame_list(path: Path, records) -> Path:
    write_text(path, "".join(f"{r.left} {r.right} {r.disparity} {r.scene}\n" for r in records))
    return path


def _scores(model_dir: Path, old_stream, unseen, device) -> dict:
    """A model's EPE on the unseen scene's test split (routed) and on each old scene's (own path)."""
    import torch

    from ragstereo.inference.model import load_model
    from ragstereo.train.trainer import evaluate

    model, _ = load_model(model_dir, device)
    rows = {}
    with torch.inference_mode():
        model.select(None)
        rows["unseen (routed)"] = evaluate(model, unseen.test, device, progress=False)["epe"]
        if unseen.name in model.scenes:
            model.select(unseen.name)
            rows["unseen (own path)"] = evaluate(model, unseen.test, device, progress=False)["epe"]
        for scene in old_stream:
            model.select(scene.name)
            rows[scene.name] = evaluate(model, scene.test, device, progress=False)["epe"]
    rows["old scenes (mean)"] = sum(rows[s.name] for s in old_stream) / len(old_stream)
    return rows


def _study_unseen(args, out: Path) -> Path:
    """After the benchmark's scenes, a night scene none of them has: (a) the routed model as it is,
    (b) MAD and full online adaptation over the night frames, (c) ``learn`` of the night scene.
    For each: EPE on the night test split and on every old scene afterwards, and ms per frame."""
    import json

    from ragstereo.cli.common import load_stream, resolve_device
    from ragstereo.continual.api import learn
    from ragstereo.inference.api import stream as run_stream
    from ragstereo.analysis.studies import Variant, unseen_table

    device = resolve_device(args.device)
    _run_variant(Variant("rag"), args, out)
    run = out / "rag" / ("seed0" if args.seeds else "")
    old = load_stream(args.benchmark, args.data_root, args.preset, 0)
    night = load_stream("synthetic-night", None, args.preset, 0)[0]
    train_list = _frame_list(out / "frames" / "night-train.txt", night.train)
    test_list = _frame_list(out / "frames" / "night-test.txt", night.test)
    rows = {}

    def stream(name, frames, model=run, **options):
        folder = out / name / "stream"
        if not (folder / "summary.json").is_file():
            run_stream(model, frames, folder, device=device, **options)
        return json.loads((folder / "summary.json").read_text())

    base = stream("no-adaptation", test_list)
    rows["routed, no adaptation"] = {**_scores(run / "model", old, night, device), "online EPE": None,
                                     "ms per frame": base["total_ms"]}
    for mode in ("mad", "full"):
        saved = out / f"adapt-{mode}" / "model"
        online = stream(f"adapt-{mode}", train_list, adapt=mode, save=None if saved.exists() else saved)
        rows[f"online adaptation ({mode})"] = {**_scores(saved, old, night, device), "online EPE": online.get("epe"),
                                               "ms per frame": online["total_ms"]}
    learned = out / "learn"
    if not (learned / "model" / "manifest.json").is_file():
        learn(run, train_list, "night", learned, device=device)
    after = stream("learn", test_list, model=learned)  # the model that learned the night scene
    rows["learn the scene, then route"] = {**_scores(learned / "model", old, night, device), "online EPE": None,
                                           "ms per frame": after["total_ms"]}
    write_text(out / "study.json", json.dumps({"study": "unseen", "benchmark": args.benchmark,
                                               "preset": args.preset, "rows": rows}, indent=2))
    path = out / "study.md"
    write_text(path, f"# Study unseen: a night scene after {args.benchmark} ({args.preset} preset)\n\n"
               + unseen_table(rows, [s.name for s in old]) + "\n\nEPE in px on the test splits after each "
               "approach; online EPE: over the night training frames while adapting; ms per frame: the "
               "stream's routing + stereo (+ adaptation) time.\n")
    return path


@command("study", "the paper's studies, one command each: ablation, reusability, growth-trend, router, "
         "task-order, permutations, repetition, unseen (each variant a run in OUT/<variant>/, then "
         "study.md/json/png)")(
    _study_options)
def cmd_study(args: argparse.Namespace) -> int:
    from ragstereo.data.benchmarks import get_benchmark
    from ragstereo.core.seeds import parse_seeds
    from ragstereo.analysis.studies import DESCRIPTIONS

    if args.list or args.name is None:
        width = max(map(len, DESCRIPTIONS))
        print("\n".join(f"{name.ljust(width)}  {text}" for name, text in DESCRIPTIONS.items()))
        return 0 if args.list else 2
    seeds = parse_seeds(args.seeds) if args.seeds else [0]  # refuses a bad list before any run
    scenes = [ref.name for ref in get_benchmark(args.benchmark).scenes]
    out = args.out or Path("runs") / f"study-{args.name}-{args.benchmark}-{args.preset}"
    with folder_lock(out, "study folder"):
        return _study(args, out, seeds, scenes)


def _study(args: argparse.Namespace, out: Path, seeds: list[int], scenes: list[str]) -> int:
    from ragstereo.analysis.studies import difficulty_orders, static_variants, write_study

    if args.name == "unseen":
        if len(seeds) > 1:
            raise ValueError("study unseen runs at one seed")
        path = _study_unseen(args, out)
        print("\n" + path.read_text())
        return 0
    variants = list(static_variants(args.name, scenes))
    results = {v.name: _run_variant(v, args, out) for v in variants}
    meta = {"benchmark": args.benchmark, "preset": args.preset, "seeds": seeds, "supervision": args.supervision,
            "run_options": args.run_options}
    if args.name == "task-order":  # the difficulty is measured by the probe, then the two orders run
        meta["difficulty"], ordered = difficulty_orders(results["single"])
        results.update({v.name: _run_variant(v, args, out) for v in ordered})
        variants = variants[1:] + ordered  # the probe itself is not an order of the study
    out.mkdir(parents=True, exist_ok=True)
    path = write_study(out, args.name, variants, results, meta)
    print("\n" + path.read_text().split("\n\nFAE: mean error")[0])
    print(f"\nwrote {path}, study.json, study.png")
    return 0
