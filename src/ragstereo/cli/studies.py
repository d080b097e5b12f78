"""``ragstereo study NAME``: one of the paper's studies, each variant a ``ragstereo run``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ragstereo.cli.common import command, number


def _study_options(p: argparse.ArgumentParser) -> None:
    from ragstereo.studies import STUDIES

    p.add_argument("name", nargs="?", choices=STUDIES, metavar="NAME", help=", ".join(STUDIES))
    p.add_argument("--list", action="store_true", help="describe every study and exit")
    p.add_argument("--benchmark", default="synthetic-weather")
    p.add_argument("--preset", default="cpu", choices=["smoke", "cpu", "paper"])
    p.add_argument("--seeds", help="e.g. 0,1,2: every variant at each seed (OUT/<variant>/seed<k>/); "
                   "default: seed 0 in OUT/<variant>/")
    p.add_argument("--out", type=Path, help="default runs/study-<name>-<benchmark>-<preset>; finished variants "
                   "are reused, interrupted ones resumed")
    p.add_argument("--data-root", type=Path)
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    p.add_argument("--steps", type=number(int, at_least=0), help="training iterations per scene for every variant")
    p.add_argument("--supervision", default="supervised", choices=["supervised", "self"])


def _run_variant(variant, args, out: Path) -> list:
    """``ragstereo run`` with the variant's flags into ``OUT/<variant>/``; its results per seed."""
    from ragstereo.cli import build_parser
    from ragstereo.cli.runs import cmd_run
    from ragstereo.results import RunResults
    from ragstereo.seeds import parse_seeds
    from ragstereo.studies import run_folders

    argv = ["run", "--benchmark", args.benchmark, "--preset", args.preset, "--device", args.device,
            "--supervision", args.supervision, "--out", str(out / variant.name), *variant.flags]
    argv += ["--seeds", args.seeds] if args.seeds else ["--seed", "0"]
    if args.data_root is not None:
        argv += ["--data-root", str(args.data_root)]
    if args.steps is not None:
        argv += ["--steps", str(args.steps)]
    print(f"\n== study variant {variant.name}: ragstereo {' '.join(argv)}")
    if cmd_run(build_parser().parse_args(argv)) != 0:
        raise RuntimeError(f"variant {variant.name} failed")
    return [RunResults.read(d) for d in run_folders(out, variant, parse_seeds(args.seeds) if args.seeds else None)]


@command("study", "the paper's studies, one command each: ablation, reusability, growth-trend, router, "
         "task-order, permutations (each variant a run in OUT/<variant>/, then study.md/json/png)")(_study_options)
def cmd_study(args: argparse.Namespace) -> int:
    from ragstereo.data.benchmarks import get_benchmark
    from ragstereo.seeds import parse_seeds
    from ragstereo.studies import DESCRIPTIONS, difficulty_orders, static_variants, write_study

    if args.list or args.name is None:
        width = max(map(len, DESCRIPTIONS))
        print("\n".join(f"{name.ljust(width)}  {text}" for name, text in DESCRIPTIONS.items()))
        return 0 if args.list else 2
    seeds = parse_seeds(args.seeds) if args.seeds else [0]  # refuses a bad list before any run
    scenes = [ref.name for ref in get_benchmark(args.benchmark).scenes]
    out = args.out or Path("runs") / f"study-{args.name}-{args.benchmark}-{args.preset}"
    variants = list(static_variants(args.name, scenes))
    results = {v.name: _run_variant(v, args, out) for v in variants}
    meta = {"benchmark": args.benchmark, "preset": args.preset, "seeds": seeds, "supervision": args.supervision}
    if args.name == "task-order":  # the difficulty is measured by the probe, then the two orders run
        meta["difficulty"], ordered = difficulty_orders(results["single"])
        results.update({v.name: _run_variant(v, args, out) for v in ordered})
        variants = variants[1:] + ordered  # the probe itself is not an order of the study
    out.mkdir(parents=True, exist_ok=True)
    path = write_study(out, args.name, variants, results, meta)
    print("\n" + path.read_text().split("\n\nFAE: mean error")[0])
    print(f"\nwrote {path}, study.json, study.png")
    return 0
