"""Continual runs: ``run`` one method over a stream, ``compare`` several, ``report`` one."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ragstereo.cli.common import command, load_stream, number, resolve_device, seed_everything, size_type


RUN_DEFAULTS = {"benchmark": "synthetic-weather", "method": "rag", "preset": "cpu", "supervision": "supervised",
                "seed": 0}
INIT_HELP = ("where every network starts: pretrained (default: the weights shipped for the preset's network, the "
             "base network and RAG's supernet; from scratch where none ship, as for smoke), scratch, or a "
             "ragstereo pretrain folder")
CONFIG_KEYS = {"command", "benchmark", "method", "preset", "supervision", "seed", "device", "scenes", "settings",
               "init"}


def _run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, help="a run's config.yaml: repeat that run (its benchmark, method, preset, "
                   "seed, supervision and every setting); options given here override the file")
    p.add_argument("--benchmark", help="default synthetic-weather")
    p.add_argument("--task", choices=["stereo", "depth"], help="stereo (default), or monocular depth from the "
                   "left view with the same cells, search and growth (rag, finetune, expert-gate, learn-to-grow, joint)")
    p.add_argument("--method", help="rag (default), finetune, ewc, icarl, expert-gate, learn-to-grow, joint, moe")
    p.add_argument("--preset", choices=["smoke", "cpu", "paper"], help="default cpu")
    p.add_argument("--out", type=Path, help="run folder (default runs/<benchmark>-<method>-<preset>); "
                   "an interrupted run there is resumed")
    p.add_argument("--data-root", type=Path)
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    p.add_argument("--seed", type=int, help="default 0")
    p.add_argument("--seeds", help="several seeds, e.g. 0,1,2: each its own run (and rendering of a procedural "
                   "benchmark) in OUT/seed<k>/, then their comparison with mean ± std in OUT")
    p.add_argument("--steps", type=number(int, at_least=0), help="training iterations per scene (default: the preset's); in self mode the "
                   "adaptation's, where 0 leaves the adaptation out")
    _search_options(p)
    p.add_argument("--grow", choices=["feature", "matching", "both"], help="growth: the parts that grow (default "
                   "both); the other part reuses the first scene's units, frozen (the paper's ablation)")
    p.add_argument("--order", help="the scenes in this order: comma-separated names or 0-based indices of the "
                   "benchmark's scenes (a subset is allowed), or 'reverse'")
    p.add_argument("--supervision", choices=["supervised", "self"],
                   help="self: no training labels of the scenes; search and growth on the colour-transferred "
                   "proxy (synthetic-proxy), training with the photometric loss (default: supervised)")
    p.add_argument("--no-colour-transfer", action="store_true", help="self mode: search and grow on the proxy "
                   "as it is (the ablation of the colour transfer)")
    p.add_argument("--pretrain-steps", type=number(int, at_least=0), help="self mode: supervised steps on the proxy")
    p.add_argument("--adapt-lr", type=number(above=0), help="self mode: learning rate of the adaptation to each scene "
                   "(default: the training one)")
    p.add_argument("--adapt-crop", type=size_type, metavar="HxW", help="self mode: crop of the adaptation to each "
                   "scene (default: the training one)")
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast (fp32 weights) in training and "
                   "evaluation, on CPU or CUDA; see the README for its speed and accuracy")
    p.add_argument("--router-similarity", choices=["inverse", "log"], help="the Scene Router's contrastive "
                   "similarity: inverse MSE (default, the paper's; saturates once an autoencoder fits) or -log MSE")
    p.add_argument("--init", help=INIT_HELP)
    p.add_argument("--tensorboard", action="store_true", help="mirror the logs as TensorBoard scalars in "
                   "OUT/tensorboard (losses, validation, search and growth probabilities; the tensorboard extra)")
    p.add_argument("--ewc-lambda", type=number(at_least=0), help="EWC penalty weight")
    p.add_argument("--ewc-mode", choices=["separate", "online"], help="EWC: one Fisher per scene or one running")


def _search_options(p: argparse.ArgumentParser) -> None:
    """The cell search's and the growth's options of ``run``."""
    p.add_argument("--search-epochs", type=number(int, at_least=0), help="cell-search epochs per scene (0: base genotype)")
    p.add_argument("--growth-epochs", type=number(int, at_least=0), help="growth epochs per scene")
    p.add_argument("--update-rule", choices=["additive", "softmax"], help="search and growth: keep probabilities "
                   "additive (default, as the MdeNAS and RAG references) or replace them by their softmax "
                   "(equation 7 as written; stays near uniform)")
    p.add_argument("--search-samples", type=number(int, at_least=1), help="search and growth: samples scored per epoch on the same "
                   "weights (1: only the trained one)")
    p.add_argument("--grace-epochs", type=number(int, at_least=0), help="search and growth: epochs of uniform sampling before ranking")
    p.add_argument("--recalibrate", type=number(int, at_least=0), help="search and growth: training batches that rebuild a sample's "
                   "BatchNorm statistics before it is scored (0: off)")
    p.add_argument("--max-skip", type=number(int, at_least=0), help="cell search: at most this many skip edges per "
                   "derived cell (default 2, as P-DARTS and DARTS+); the least confident skips become their best "
                   "other op")
    p.add_argument("--no-skip-cap", action="store_true", help="cell search: no cap on skip edges (wave 1)")
    p.add_argument("--no-inherit", action="store_true", help="new units start from random weights instead of the "
                   "search supernet's")
    p.add_argument("--no-inherit-base", action="store_true", help="from a pretrained start, new units take "
                   "everything from the search supernet, nothing from the pretrained base network")
    p.add_argument("--guard-steps", type=number(int, at_least=0), help="cell search: a derived genotype replaces "
                   "the base one only if it validates better after this many training steps, both from their "
                   "inherited weights (0: always take the derived one; default: the preset's)")
    p.add_argument("--c0", type=number(at_least=0), help="growth: iteration record of old units")
    p.add_argument("--gamma", type=number(above=0), help="growth: old units' probability over the new one's")
    p.add_argument("--score", choices=["error", "linear", "reuse"], help="growth validation score")
    p.add_argument("--phi-ratio", type=number(above=0), help="growth: target reused parameters / base parameters")


def apply_config(args) -> None:
    """Fill the run options left unset from ``--config`` (a run's config.yaml), then from the defaults."""
    import yaml

    config = {}
    if getattr(args, "config", None) is not None:
        try:
            config = yaml.safe_load(args.config.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"{args.config}: unreadable config ({exc})") from None
        if not isinstance(config, dict):
            raise ValueError(f"{args.config}: a run's config.yaml is a mapping")
        unknown = sorted(set(config) - CONFIG_KEYS)
        if unknown:
            raise ValueError(f"{args.config}: unknown key {unknown[0]!r}; known: {sorted(CONFIG_KEYS)}")
        if config.get("command", "run") != "run":
            raise ValueError(f"{args.config}: a config of {config['command']!r}, not of run")
    for key, default in RUN_DEFAULTS.items():
        if getattr(args, key, None) is None:
            setattr(args, key, config.get(key, default))
    if getattr(args, "order", None) is None and config.get("scenes"):  # the scene order the run had
        args.order = ",".join(config["scenes"])
    if getattr(args, "init", None) is None and config:  # the start it had (a run records a pretrained one)
        args.init = config["init"]["folder"] if isinstance(config.get("init"), dict) else "scratch"
    args.config_settings = config.get("settings")


def resolve_preset(args):
    """The preset with the command line's overrides applied (unset options keep the preset's values,
    or the ``--config`` file's)."""
    from dataclasses import replace

    from ragstereo.presets import get_preset, preset_from_dict

    if hasattr(args, "config") and not hasattr(args, "config_settings"):  # run's options, not filled in yet
        apply_config(args)
    settings = getattr(args, "config_settings", None)
    preset = preset_from_dict(settings) if settings is not None else get_preset(args.preset)
    if getattr(args, "task", None) is not None:
        preset = replace(preset, net=replace(preset.net, task=args.task))
    if getattr(args, "steps", None) is not None:  # 0 is meaningful: in self mode, the proxy's training only
        preset = replace(preset, train=replace(preset.train, steps=args.steps))
    if getattr(args, "bf16", False):
        preset = replace(preset, train=replace(preset.train, bf16=True))
    growth = _growth_overrides(args)
    preset = replace(preset, search=_search_overrides(args, preset.search))
    preset = replace(preset, growth=replace(preset.growth, **_loop_overrides(args), **growth))
    if getattr(args, "router_similarity", None) is not None:
        preset = replace(preset, router=replace(preset.router, similarity=args.router_similarity))
    baselines = {k: getattr(args, k) for k in ("ewc_lambda", "ewc_mode") if getattr(args, k, None) is not None}
    if baselines:
        preset = replace(preset, baselines=replace(preset.baselines, **baselines))
    if getattr(args, "supervision", "supervised") == "self":  # c0 and phi of self mode live in preset.selfsup
        preset = replace(preset, selfsup=replace(preset.selfsup, **_selfsup_overrides(args, growth)))
    return preset


def _loop_overrides(args) -> dict:
    """Settings of the MdeNAS loop that the cell search and the growth share."""
    return {k: getattr(args, a) for k, a in (("rule", "update_rule"), ("samples_per_epoch", "search_samples"),
                                             ("grace_epochs", "grace_epochs"), ("recalibrate", "recalibrate"))
            if getattr(args, a, None) is not None}


def _search_overrides(args, search):
    """The cell search's settings with the command line's overrides."""
    from dataclasses import replace

    own = {k: getattr(args, a) for k, a in (("epochs", "search_epochs"), ("guard_steps", "guard_steps"))
           if getattr(args, a, None) is not None}
    if getattr(args, "no_inherit", False):
        own["inherit"] = False
    if getattr(args, "no_inherit_base", False):
        own["inherit_base"] = False
    if getattr(args, "max_skip", None) is not None or getattr(args, "no_skip_cap", False):
        if getattr(args, "max_skip", None) is not None and args.no_skip_cap:
            raise ValueError("--max-skip and --no-skip-cap contradict each other")
        own["max_skip"] = None if args.no_skip_cap else args.max_skip
    return replace(search, **_loop_overrides(args), **own)


def _growth_overrides(args) -> dict:
    """The growth settings the command line sets (the search's shared loop settings apart)."""
    growth = {k: getattr(args, a) for k, a in (("epochs", "growth_epochs"), ("c0", "c0"), ("gamma", "gamma"),
                                               ("score", "score"), ("phi_ratio", "phi_ratio"))
              if getattr(args, a, None) is not None}
    if getattr(args, "grow", None) is not None:
        growth["parts"] = ("feature", "matching") if args.grow == "both" else (args.grow,)
    return growth


def _selfsup_overrides(args, growth: dict) -> dict:
    """Self mode's settings the command line sets (its c0 and phi are growth's options)."""
    selfsup = {k: v for k, v in growth.items() if k in ("c0", "phi_ratio")}
    if getattr(args, "steps", None) is not None:  # in self mode the training per scene is the adaptation
        selfsup["adapt_steps"] = args.steps
    if getattr(args, "no_colour_transfer", False):
        selfsup["transfer"] = False
    if getattr(args, "pretrain_steps", None) is not None:
        selfsup["pretrain_steps"] = args.pretrain_steps
    if getattr(args, "adapt_lr", None) is not None:
        if args.adapt_lr <= 0:
            raise ValueError("--adapt-lr must be positive")
        selfsup["adapt_lr"] = args.adapt_lr
    if getattr(args, "adapt_crop", None) is not None:
        selfsup["adapt_crop"] = args.adapt_crop
    return selfsup


def _run_method(method: str, preset, stream, out: Path, args, device) -> dict:
    """Run (or resume) one method over ``stream`` into ``out``; returns its results."""
    from dataclasses import asdict

    from ragstereo.continual.runner import run_stream
    from ragstereo.continual.strategies import StrategyContext, get_strategy
    from ragstereo.distributed import is_main
    from ragstereo.training import JsonlLog

    strategy_cls = get_strategy(method)
    out.mkdir(parents=True, exist_ok=True)
    resolved = {"command": "run", "benchmark": args.benchmark, "method": method, "preset": args.preset,
                "supervision": args.supervision, "seed": args.seed, "device": str(device),
                "scenes": [s.name for s in stream],
                "settings": json.loads(json.dumps(asdict(preset)))}
    proxy = None
    if args.supervision == "self":
        proxy = load_stream(preset.selfsup.proxy, None, args.preset, args.seed)[0]
    mirror = None
    if getattr(args, "tensorboard", False) and is_main():
        from ragstereo.tensorboard import TensorBoardMirror

        mirror = TensorBoardMirror(out / "tensorboard")
    from ragstereo.models import resolve_initialisation

    init = resolve_initialisation(getattr(args, "init", None) or "pretrained", preset.net)
    if init is not None:
        resolved["init"] = init.describe()
    context = StrategyContext(preset, device, args.seed, JsonlLog(out / "metrics.jsonl", mirror, method=method),
                              progress=is_main(), supervision=args.supervision, proxy=proxy, init=init)
    print(f"{method} on {args.benchmark} ({len(stream)} scenes: {', '.join(s.name for s in stream)}), "
          f"preset {args.preset}, {device}; run folder {out}")
    try:
        results = run_stream(strategy_cls(context), stream, out, args.benchmark, args.preset, args.seed,
                             progress=is_main(), config=resolved)
    finally:
        if mirror is not None:
            mirror.close()
    if is_main():
        from ragstereo.report import write_report

        write_report(out)
    return results


def _seed_list(args) -> list[tuple[int, Path | None]]:
    """(seed, sub-folder) per run: ``--seeds`` gives each seed ``seed<k>/``; ``--seed`` none (as before)."""
    from ragstereo.seeds import parse_seeds

    if getattr(args, "seeds", None) is None:
        return [(args.seed, None)]
    return [(seed, Path(f"seed{seed}")) for seed in parse_seeds(args.seeds)]


@command("run", "learn a benchmark's scenes in order with a continual method and evaluate")(_run_options)
def cmd_run(args: argparse.Namespace) -> int:
    from ragstereo.continual.strategies import get_strategy
    from ragstereo.data.benchmarks import order_stream
    from ragstereo.results import format_results

    apply_config(args)
    get_strategy(args.method)  # an unknown method fails before any data is rendered
    preset = resolve_preset(args)
    seeds = _seed_list(args)
    suffix = ("-self" if args.supervision == "self" else "") + ("-depth" if preset.net.task == "depth" else "")
    out = args.out or Path("runs") / f"{args.benchmark}-{args.method}-{args.preset}{suffix}"
    device = resolve_device(args.device)
    folders = []
    for seed, sub in seeds:
        args.seed = seed
        seed_everything(seed)
        stream = order_stream(load_stream(args.benchmark, args.data_root, args.preset, seed), args.order)
        folder = out / sub if sub else out
        print(format_results(_run_method(args.method, preset, stream, folder, args, device)))
        print(f"tables and plots: {folder / 'report.md'}, matrix.png, last_row.png")
        folders.append(folder)
    if len(folders) > 1:
        from ragstereo.distributed import is_main
        from ragstereo.report import compare_runs

        if is_main():
            path = compare_runs(folders, out)
            print(path.read_text().split("\n## Which differences")[0])
            print(f"over seeds: {path}, comparison.json, fae_per_seed.png, last_row.png")
    return 0


def _compare_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--benchmark", default="synthetic-weather")
    p.add_argument("--methods", default="all", help="all, or a comma-separated list of methods")
    p.add_argument("--preset", default="cpu", choices=["smoke", "cpu", "paper"])
    p.add_argument("--out", type=Path, default=Path("runs/compare"), help="one run folder per method inside; "
                   "finished runs are reused, interrupted ones resumed")
    p.add_argument("--data-root", type=Path)
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--seeds", help="several seeds, e.g. 0,1,2: each method and seed its own run in "
                   "OUT/<method>/seed<k>/ (each seed renders its own copy of a procedural benchmark); the table "
                   "gives mean ± std and a verdict per pair of methods")
    p.add_argument("--steps", type=number(int, at_least=0), help="training iterations per scene (default: the preset's)")
    p.add_argument("--no-sgbm", action="store_true", help="leave out the classical SGBM row")
    p.add_argument("--task", choices=["stereo", "depth"], help="stereo (default), or monocular depth from the "
                   "left view with the same cells, search and growth (rag, finetune, expert-gate, learn-to-grow, joint)")
    p.add_argument("--init", help=INIT_HELP)
    p.add_argument("--supervision", default="supervised", choices=["supervised", "self"])


@command("compare", "run several continual methods on one benchmark and compare them")(_compare_options)
def cmd_compare(args: argparse.Namespace) -> int:
    from ragstereo.continual.strategies import STRATEGIES
    from ragstereo.distributed import is_main
    from ragstereo.report import load_results, write_comparison

    preset = resolve_preset(args)
    task = preset.net.task
    methods = ([m for m, cls in STRATEGIES.items() if task in cls.tasks] if args.methods == "all"
               else [m.strip() for m in args.methods.split(",") if m.strip()])
    unknown = [m for m in methods if m not in STRATEGIES]
    if unknown or not methods:
        raise ValueError(f"unknown methods {unknown}; known: {sorted(STRATEGIES)}")
    unable = [m for m in methods if task not in STRATEGIES[m].tasks]
    if unable:
        raise ValueError(f"{', '.join(unable)} cannot learn the {task} task")
    device = resolve_device(args.device)
    results, sgbm, runs = [], None, _seed_list(args)
    for seed, sub in runs:
        args.seed = seed
        stream = load_stream(args.benchmark, args.data_root, args.preset, seed)
        for method in methods:
            run_dir = args.out / method / sub if sub else args.out / method
            done = run_dir / "results.json"
            if done.is_file():
                res = load_results(run_dir)
                if res.setting() != (args.benchmark, args.preset, [s.name for s in stream], args.supervision, task):
                    raise ValueError(f"{run_dir} holds a run of another benchmark, preset or supervision; "
                                     "choose a new --out")
                print(f"{method}: reusing {done}")
            else:
                seed_everything(seed)
                res = _run_method(method, preset, stream, run_dir, args, device)
            results.append(res if res.seed is not None else res.replace(seed=seed))
        if sgbm is None and not args.no_sgbm and task == "stereo" and is_main():  # the classical row on the first seed's rendering
            sgbm = _sgbm_rows(stream, preset.net.maxdisp, args.out / "sgbm.json")
    seeds = [seed for seed, _ in runs]
    meta = {"benchmark": args.benchmark, "preset": args.preset, "seed": seeds[0] if len(seeds) == 1 else seeds,
            "seeds": seeds, "methods": methods, "supervision": args.supervision, "task": task}
    if not is_main():
        return 0
    path = write_comparison(args.out, results, sgbm, meta)
    print(path.read_text().split("\n\nFAE: mean error")[0])
    print(f"wrote {path}, comparison.json, last_row.png, fae_per_seed.png, matrices.png")
    return 0


def _sgbm_rows(stream, maxdisp: int, cache: Path) -> dict | None:
    """SGBM's error on every scene's test split (cached beside the comparison); None without OpenCV."""
    import importlib.util

    if cache.is_file():
        return json.loads(cache.read_text())
    if importlib.util.find_spec("cv2") is None:
        print("OpenCV is not installed (pip install 'ragstereo[sgbm]'): no SGBM row")
        return None
    from ragstereo.classical import evaluate_sgbm

    start = time.perf_counter()
    rows = [evaluate_sgbm(scene.test, maxdisp) for scene in stream]
    epe, d1 = [r["epe"] for r in rows], [r["d1"] for r in rows]
    data = {"scenes": [s.name for s in stream], "epe": epe, "d1": d1,
            "fae": {"epe": sum(epe) / len(epe), "d1": sum(d1) / len(d1)},
            "seconds": round(time.perf_counter() - start, 2)}
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps(data, indent=2))
    return data


def _report_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", type=Path, nargs="+", metavar="RUN", help="finished run folders (holding results.json)")
    p.add_argument("--out", type=Path, help="with several runs (an ablation, seeds): the folder for their "
                   "comparison.md, comparison.json and plots")


@command("report", "tables and plots of one finished run, or a comparison of several")(_report_options)
def cmd_report(args: argparse.Namespace) -> int:
    from ragstereo.report import compare_runs, write_report

    if len(args.runs) == 1 and args.out is None:
        path = write_report(args.runs[0])
        print(path.read_text().split("\n## Error matrix")[0])
        print(f"wrote {path}, matrix.png, last_row.png")
        return 0
    if args.out is None:
        raise ValueError("several runs are compared into a folder: pass --out")
    path = compare_runs(args.runs, args.out)
    print(path.read_text().split("\n## Error after")[0])
    print(f"wrote {path}, comparison.json, last_row.png, matrices.png")
    return 0


def _learn_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, required=True, help="the run folder (or its model/) of a continual model")
    p.add_argument("--frames", type=Path, required=True, help="the scene's frames: a folder with left/ and right/ "
                   "(and disparity/) or a frame list 'left right [disparity]', as stream reads")
    p.add_argument("--scene", required=True, help="the new scene's name")
    p.add_argument("--out", type=Path, required=True, help="where the grown model goes (OUT/model, learn.json)")
    p.add_argument("--supervision", default="self", choices=["self", "gt"], help="self (default): no ground truth "
                   "read, search and growth on the colour-transferred proxy, photometric adaptation; gt: the "
                   "frames' disparities")
    p.add_argument("--preset", choices=["smoke", "cpu", "paper"], help="default: the settings the model was run with")
    p.add_argument("--held-out", type=number(above=0), default=0.1, help="share of the frames held out (router "
                   "calibration, evaluation), default 0.1")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])


@command("learn", "learn a new scene from your own frames into a saved continual model (old scenes untouched)")(
    _learn_options)
def cmd_learn(args: argparse.Namespace) -> int:
    from ragstereo.cli.common import model_dir
    from ragstereo.continual.learn import learn_scene
    from ragstereo.locks import folder_lock
    from ragstereo.presets import get_preset
    from ragstereo.streaming import read_frames

    frames = read_frames(args.frames)
    with folder_lock(args.out, "learn folder"):
        summary = learn_scene(model_dir(args.model), frames, args.scene, args.out, supervision=args.supervision,
                              preset=get_preset(args.preset) if args.preset else None,
                              device=resolve_device(args.device), seed=args.seed, held_out=args.held_out)
    print(f"learned {args.scene!r} from {summary['train']} frames ({len(summary['held_out'])} held out) as scene "
          f"{summary['index']}; the model now knows {', '.join(summary['scenes'])}: {args.out / 'model'}")
    held = summary["held_out_eval"]
    if "routed_to_new_scene" in held:
        print(f"the router sends {100 * held['routed_to_new_scene']:.0f} % of the held-out frames to {args.scene!r}")
    if "own_path" in held:
        print(f"held-out EPE {held['own_path']['epe']:.3f} px, D1 {100 * held['own_path']['d1']:.2f} % on its path; "
              f"routed {held['routed']['epe']:.3f} px")
    return 0
