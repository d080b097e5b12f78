"""``evaluate``: a saved model's scores on every scene of a benchmark, with SGBM and the error by disparity band
beside it where asked."""

from __future__ import annotations

import argparse
from pathlib import Path

from ragstereo.cli.common import command, device_option, load_stream, model_dir, number, preset_option, resolve_device
from ragstereo.cli.inference import DEPTH_REFINE, refine_options, scale_option
from ragstereo.cli.run_settings import DETECTION_BENCHMARK
from ragstereo.tasks.task import task_of


def _evaluate_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, required=True, help="model folder (or a run folder holding model/)")
    p.add_argument("--benchmark", help=f"default synthetic-weather ({DETECTION_BENCHMARK} for a detector)")
    preset_option(p)
    p.add_argument("--data-root", type=Path)
    p.add_argument("--split", default="test", choices=["train", "val", "test"])
    p.add_argument("--seed", type=int, default=0)
    device_option(p)
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast (fp32 weights)")
    p.add_argument("--limit", type=number(int, at_least=1), metavar="N", help="the first N pairs of each scene's "
                   "split only (default: all)")
    scale_option(p)
    p.add_argument("--auto-scale", action="store_true", help="choose the scale per pair as predict does without "
                   "--scale (a coarse pass at quarter size estimates the pair's disparities)")
    refine_options(p, "each pair")
    p.add_argument("--polish", action="store_true", help="polish each answer at the pair's size as predict does by "
                   "default (census matching within a few px of it; stereo models)")
    p.add_argument("--sgbm", action="store_true", help="OpenCV SGBM on the same pairs beside it (the benchmark's "
                   "disparity range, the default settings of ragstereo sgbm)")
    p.add_argument("--bands", metavar="EDGES", help="the error by true disparity in these bands too, px, e.g. "
                   "0,8,16,24,32,48,64 (pixels outside them are left out of the bands only)")


@command("evaluate", "EPE / D1 of a trained model on every scene of a benchmark")(_evaluate_options)
def cmd_evaluate(args: argparse.Namespace) -> int:
    import torch

    from ragstereo.cli.score_lines import score_line
    from ragstereo.core.memory import keep_freed_memory
    from ragstereo.data.benchmarks import disparity_range
    from ragstereo.inference.adaptation import refined
    from ragstereo.inference.api import Model
    from ragstereo.inference.model import load_model, model_scenes
    from ragstereo.inference.polish import PolishSettings
    from ragstereo.inference.sizing import upscale_limit
    from ragstereo.inference.tiling import auto_scaled, polished, rescaled
    from ragstereo.tasks.metrics import BandMeter
    from ragstereo.train.trainer import evaluate

    keep_freed_memory()  # a full-size pair's tensors reuse freed memory instead of faulting in fresh pages
    device = resolve_device(args.device)
    edges = _band_edges(args.bands)
    if args.auto_scale and args.scale != 1:
        raise ValueError("--auto-scale chooses the scale per pair; leave --scale out")
    model, manifest = load_model(model_dir(args.model), device)
    task = task_of(model.config)
    if args.refine and not task.photometric:
        raise ValueError(DEPTH_REFINE)
    if task.output != "disparity" and (args.sgbm or args.bands or args.auto_scale or args.polish):
        raise ValueError(f"--sgbm, --bands, --auto-scale and --polish are for stereo models (disparities); this one answers "
                         f"{task.output}")
    if task.output == "boxes" and args.scale != 1:
        raise ValueError("--scale: a detector answers boxes at the pair's own size")
    args.benchmark = args.benchmark or (DETECTION_BENCHMARK if task.output == "boxes" else "synthetic-weather")
    stream = load_stream(args.benchmark, args.data_root, args.preset, args.seed)
    trained = model_scenes(manifest)
    if args.refine and args.polish:  # as predict refines: towards the polished answer, pair by pair
        predict = scaled_run = _as_predict(Model(model, manifest, device), args)
    else:
        network = refined(model, model, args.refine, args.refine_lr)
        scaled_run = auto_scaled(network, model.config.maxdisp, upscale_limit(args.polish)) if args.auto_scale else \
            rescaled(network, args.scale, disparity=task.scales_with_width)
        predict = polished(scaled_run, PolishSettings()) if args.polish else scaled_run
    rows, beside = {}, {}
    with torch.inference_mode():
        for scene in stream:
            if model.per_scene_paths:  # each known scene's own path; a scene it never learned is routed
                model.select(scene.name if scene.name in model.scenes else None)
                if hasattr(predict, "scene"):  # it selects the path itself, each pair
                    predict.scene = scene.name if scene.name in model.scenes else None
            records = list(getattr(scene, args.split))[:args.limit]
            bands = [BandMeter(edges)] if edges else []
            rows[scene.name] = evaluate(predict, records, device, desc=f"{args.split} {scene.name}",
                                        bf16=args.bf16, net=model.config, meters=bands)
            rows[scene.name]["bands"] = bands[0].result() if bands else None
            if args.sgbm:
                beside[scene.name] = _sgbm_beside(records, disparity_range(args.benchmark, model.config.maxdisp),
                                                  edges)
    scaled = f", run at scale {args.scale:g}" if args.scale != 1 else ""
    if args.auto_scale:
        scaled += f", scale chosen per pair ({', '.join(f'{s:.2f}' for s in sorted(set(scaled_run.scales)))})"
    scaled += f", refined on each pair for {args.refine} steps (lr {args.refine_lr:g})" if args.refine else ""
    scaled += ", each answer polished" if args.polish else ""
    scaled += f", the first {args.limit} pairs of each scene" if args.limit else ""
    print(f"model trained on {', '.join(trained) or '?'}; {args.benchmark} {args.split} split{scaled}")
    for name, r in rows.items():
        if task.output != "disparity":
            print(score_line(name, r, task.output))
            continue
        print(f"{name:14s} EPE {r['epe']:7.3f} px   D1 {100 * r['d1']:6.2f} %   ({r['images']} pairs)")
        if name in beside:
            g = beside[name]
            print(f"{'  SGBM':14s} EPE {g['epe']:7.3f} px   D1 {100 * g['d1']:6.2f} %   (range {g['range']} px; "
                  f"the {'polished answer' if args.polish else 'network'}'s EPE is {r['epe'] / g['epe']:.2f}x SGBM's)")
        if r["bands"]:
            _print_bands(r["bands"], beside.get(name, {}).get("bands"))
    return 0


def _band_edges(text: str | None) -> list[float] | None:
    from ragstereo.tasks.metrics import BandMeter

    if text is None:
        return None
    try:
        edges = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"--bands takes comma-separated disparities in px, e.g. 0,8,16,32; got {text!r}") from None
    BandMeter(edges)  # refuses edges that do not rise
    return edges


def _sgbm_beside(records, span: int, edges) -> dict:
    """SGBM's EPE, D1 and bands on ``records`` (the metrics of ``ragstereo sgbm``)."""
    from ragstereo.inference.sgbm import evaluate_sgbm
    from ragstereo.tasks.metrics import BandMeter

    bands = [BandMeter(edges)] if edges else []
    result = evaluate_sgbm(records, span, meters=bands)
    return {**result, "range": span, "bands": bands[0].result() if bands else None}


def _print_bands(network: list[dict], sgbm: list[dict] | None) -> None:
    def line(label: str, cells) -> None:
        print(f"  {label:24s}" + "".join(f"{cell:>14s}" for cell in cells))

    line("true disparity (px)", ["{:g}-{:g}".format(b["low"], b["high"]) for b in network])
    line("share of the pixels", ["{:.1f} %".format(100 * b["share"]) for b in network])
    for label, bands in (("network EPE / bias", network), ("SGBM EPE / bias", sgbm)):
        if bands:
            line(label, ["{:.2f} / {:+.2f}".format(b["epe"], b["bias"]) for b in bands])


def _as_predict(model, args):
    """A predictor of the evaluation's (1, 3, H, W) pairs that answers each as ``predict`` would with these
    options (:meth:`ragstereo.inference.api.Model.predict`, polished); ``run.scales`` lists the scales used and
    ``run.scene`` is the path it forces (None: the router's)."""
    import torch

    def run(left, right):
        if left.shape[0] != 1:
            raise ValueError("--refine with --polish answers one pair at a time")
        views = [x[0].permute(1, 2, 0).cpu().numpy() for x in (left, right)]
        answer = model.predict(*views, scene=run.scene, scale=None if args.auto_scale else args.scale,
                               refine=args.refine, refine_lr=args.refine_lr, bf16=args.bf16)
        run.scales.append(model.last.scale)
        return torch.from_numpy(answer)[None].to(left.device)

    run.scales, run.scene = [], None
    return run
