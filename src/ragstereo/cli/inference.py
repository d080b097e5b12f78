"""Inference with a saved model: ``predict`` one pair, ``stream`` a sequence (``evaluate`` and ``export`` have
their own modules)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ragstereo.cli.common import command, device_option, model_dir, number, resolve_device
from ragstereo.tasks.task import task_of


def _predict_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, help="model folder (or a run folder holding model/); default: the "
                   "pretrained base network that ships with ragstereo (disparities up to its maxdisp, 36 px)")
    p.add_argument("--left", type=Path, required=True)
    p.add_argument("--right", type=Path, help="the right view (required, except by a depth model (run --task depth), "
                   "which reads the left view only)")
    p.add_argument("--out", type=Path, required=True, help="disparity file (a depth model's: depth in metres, as "
                   "KITTI depth PNG, PFM or .npy); a colourised PNG is written beside it. A detector's: OUT.txt (KITTI "
                   "label lines with scores), OUT_boxes.png (3D boxes on the left image), OUT_bev.png (bird's-eye view)")
    p.add_argument("--format", choices=["png", "pfm", "npy"], help="default: from the --out suffix, else png")
    p.add_argument("--scene", help="continual models: force the path of this scene (default: the Scene Router "
                   "chooses; a model without a router runs the last scene's)")
    device_option(p)
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast (fp32 weights): about 2x faster on a CPU "
                   "with AVX512-BF16 or AMX; see docs/results.md, Speed on CPU, for its accuracy cost")
    p.add_argument("--max-pixels", type=number(int, at_least=1), help="refuse larger pairs (default: refuse only "
                   "what this machine's memory cannot hold even in strips)")
    p.add_argument("--strip-rows", type=number(int, at_least=1), help="run the pair in horizontal strips of this "
                   "many rows (default: whole, or the tallest strips that fit the memory where the whole pair does not)")
    scale_option(p, "; --max-pixels and --strip-rows then count the resized pair", auto=True)
    refine_options(p)
    p.add_argument("--no-polish", dest="polish", action="store_false", help="answer with the network's disparity as "
                   "it is (default: polished at the pair's own size by census matching within a few px of it, edges kept "
                   "by a guided filter; docs/results.md, Polishing the network's answer)")
    camera_options(p)
    p.add_argument("--engine", choices=["auto", "torch", "onnxruntime"], default="auto", help="what runs the network: "
                   "auto (default) runs a model folder's ONNX export (MODEL/onnx, from `ragstereo export`; the shipped "
                   "base has one) on onnxruntime, which starts 1-2 s sooner than PyTorch, where that export was made "
                   "from the model's weights, nothing asked for needs PyTorch (--refine, --bf16, --strip-rows, --scene, "
                   "a GPU, a detector, a routed model) and the network runs the pair at under 0.5 megapixels "
                   "(above, PyTorch's quicker forward pass wins); else PyTorch. -v says why PyTorch ran")


def scale_option(p: argparse.ArgumentParser, more: str = "", auto: bool = False) -> None:
    chosen = ("; default: chosen per pair from a coarse pass at quarter size, which estimates the pair's largest "
              "disparity: the scale that brings it to 85 %% of the network's range (a pair of small disparities is "
              "enlarged, at most 1.5x where the answer is polished, else 2.5x, and to 200,000 pixels), and printed") if auto else ""
    p.add_argument("--scale", type=number(at_least=1 / 16, at_most=16), default=None if auto else 1.0, help="run the network "
                   "on the pair resized by this factor and answer at the input size (0.5: half size, so disparities "
                   f"up to twice the network's maxdisp{more}){chosen}")


DEPTH_REFINE = ("--refine adapts a stereo network by rebuilding the left view from the right one; a depth model "
                "reads the left view only")


def refine_options(p: argparse.ArgumentParser, per: str = "the pair") -> None:
    p.add_argument("--refine", type=number(int, at_least=0), default=0, metavar="STEPS",
                   help=f"before answering, adapt the network to {per} for this many steps with no ground truth: "
                   "towards its own polished answer where SGBM agrees with it within 1 px, or, the answer not "
                   "polished, by the self-supervised loss (photometric + smoothness); from the saved weights each "
                   "time, the saved model does not change (default 0: off; about 1-2 s a step for 370 x 250 on 2 "
                   "CPU cores)")
    p.add_argument("--refine-lr", type=number(above=0, at_most=1), default=1e-3, help="Adam learning rate of --refine")


def camera_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("depth and point cloud (written when a camera is given)")
    g.add_argument("--calib", type=Path, help="a KITTI calib_cam_to_cam.txt or a Middlebury calib.txt; a detector (run "
                   "--task detection) reads a KITTI object calib file's P2 and needs it")
    g.add_argument("--focal", type=number(above=0), help="focal length in px (instead of --calib)")
    g.add_argument("--baseline", type=number(above=0), help="baseline in metres (instead of --calib)")
    g.add_argument("--doffs", type=number(), default=0.0, help="x-offset of the principal points in px (Middlebury)")
    g.add_argument("--edge-threshold", type=number(above=0), default=1.0, help="points whose disparity differs "
                   "from a neighbour's by more than this many px (flying pixels at depth edges) are left out")


def resolve_camera(args):
    """The camera of ``--calib`` or ``--focal``/``--baseline``; None without either."""
    from ragstereo.inference.geometry import StereoCamera, read_calib

    if args.calib is not None:
        if args.focal is not None or args.baseline is not None:
            raise ValueError("give --calib or --focal/--baseline, not both")
        return read_calib(args.calib)
    if (args.focal is None) != (args.baseline is None):
        raise ValueError("--focal and --baseline go together")
    return StereoCamera(args.focal, args.baseline, args.doffs) if args.focal is not None else None


def write_depth(out: Path, disparity, image, camera, edge_threshold: float) -> str:
    """``<out>_depth.npy`` (metres, 0 where none) and ``<out>.ply``; returns what was written, for people."""
    from ragstereo.inference.geometry import write_depth_and_points

    depth_path, ply = out.with_name(out.stem + "_depth.npy"), out.with_suffix(".ply")
    done = write_depth_and_points(depth_path, ply, disparity, image, camera, edge_threshold)
    span = done["depth_range"]
    near = f"{span[0]:.2f}..{span[1]:.2f} m" if span else "no valid pixel"
    return (f"; depth {near} in {depth_path}; {done['points']:,} points in {ply} ({done['flying_pixels']:,} flying "
            f"pixels at depth edges left out, threshold {edge_threshold:g} px)")


@command("predict", "disparity of one stereo pair")(_predict_options)
def cmd_predict(args: argparse.Namespace) -> int:
    import numpy as np

    from ragstereo.core.memory import keep_freed_memory
    from ragstereo.data import formats
    from ragstereo.inference.shipped import shipped_base_model

    keep_freed_memory()  # on either engine, as the figures in docs/results.md were measured
    folder = model_dir(args.model) if args.model else shipped_base_model()
    engine, why = choose_engine(args, folder)
    if engine == "torch":
        from ragstereo.inference.api import load_model

        api = load_model(folder, resolve_device(args.device))
        model, manifest, where = api.network, api.manifest, str(api.device)
        if task_of(model.config).output == "boxes":
            from ragstereo.cli.predict_boxes import predict_boxes

            return predict_boxes(api, args)
    else:
        from ragstereo.core.checkpoint import read_manifest
        from ragstereo.inference.onnx_predict import OnnxStereo

        api, model, manifest, where = OnnxStereo(engine), None, read_manifest(folder), "cpu, onnxruntime"
    task = task_of(manifest["model"]["config"].get("task", "stereo"))
    camera = resolve_camera(args)
    if args.right is None and task.views == 2:
        raise ValueError("--right is required: a stereo model needs both views (only a depth model reads the left alone)")
    if args.refine and not task.photometric:
        raise ValueError(DEPTH_REFINE)
    if task.output != "disparity" and camera is not None:
        raise ValueError("the camera options turn disparity into depth; a depth model answers in metres already")
    left = formats.read_image(args.left, args.max_pixels)
    right = formats.read_image(args.right, args.max_pixels) if args.right is not None else left
    if left.shape != right.shape:
        raise ValueError(f"left {left.shape[1]}x{left.shape[0]} and right {right.shape[1]}x{right.shape[0]} "
                         "images differ in size")
    fmt = args.format or (args.out.suffix.lstrip(".").lower() if args.out.suffix.lower() in (".png", ".pfm", ".npy")
                          else "png")
    out = args.out if args.out.suffix.lower() == f".{fmt}" else args.out.with_suffix(f".{fmt}")
    colour = out.with_name(out.stem + "_color.png")
    inputs = {args.left.resolve(), (args.right or args.left).resolve()}
    outputs = [out, colour] + ([out.with_name(out.stem + "_depth.npy"), out.with_suffix(".ply")] if camera else [])
    if any(path.resolve() in inputs for path in outputs):
        raise ValueError(f"--out {out} would overwrite an input image; choose another name")
    if model is None:
        disp = api.predict(left, right, scale=args.scale, max_pixels=args.max_pixels, polish=args.polish)
    else:
        disp = api.predict(left, right, scene=args.scene, scale=args.scale, refine=args.refine, refine_lr=args.refine_lr,
                           bf16=args.bf16, strip_rows=args.strip_rows, max_pixels=args.max_pixels, polish=args.polish)
    (height, width), rows, seconds, scale = api.last.size, api.last.strip_rows, api.last.seconds, api.last.scale
    note = "" if model is None else _path_note(model)
    if api.last.chosen and api.last.estimate is not None:
        note += f"; scale {scale:.2f} chosen (a coarse pass estimates disparities up to {api.last.estimate:.0f} px)"
    elif scale != 1:
        note += f"; run at {width}x{height} (scale {scale:g})"
    if args.refine:
        note += f"; refined on the pair for {args.refine} steps (lr {args.refine_lr:g})"
        note += " towards its polished answer" if api.last.polished else " by the photometric loss"
    if api.last.polished:
        note += "; polished (SGBM's answer competing, local census matching around it; --no-polish: the network's own answer)"
    if rows is not None:
        from ragstereo.inference.tiling import STRIP_OVERLAP

        note += f"; in {-(-height // rows)} strips of {rows} rows (each reading {STRIP_OVERLAP} more above and below)"
    if why and args.verbose:
        note += f"; on PyTorch: {why}"
    formats.write_disparity(out, disp, fmt=fmt)  # a depth model's metres: the PNG code of KITTI depth is the same
    if task.output == "depth":
        formats.write_color_disparity(colour, 1.0 / np.maximum(disp, 1e-3), max_disp=1.0)  # inverse depth: near is warm
        print(f"wrote {out} and {colour} ({disp.shape[1]}x{disp.shape[0]}, depth {disp.min():.2f}..{disp.max():.2f} m, "
              f"{seconds * 1000:.0f} ms on {where}{note})")
        return 0
    reach = manifest["model"]["config"]["maxdisp"] / scale  # the largest disparity it can answer
    formats.write_color_disparity(colour, disp, max_disp=reach)
    depth = write_depth(out, disp, left, camera, args.edge_threshold) if camera is not None else ""
    print(f"wrote {out} and {colour} ({disp.shape[1]}x{disp.shape[0]}, disparity {disp.min():.2f}..{disp.max():.2f} px, "
          f"{seconds * 1000:.0f} ms on {where}{note}){depth}")
    print(saturation_hint(disp, reach, scale), end="")
    return 0


def choose_engine(args: argparse.Namespace, folder: Path):
    """What runs ``predict``: ``"torch"`` and, where onnxruntime was possible but is not used, why
    (empty where torch was asked for); or the export (:class:`~ragstereo.inference.onnx_predict.Graph`)
    and an empty string. ``--engine onnxruntime`` where it cannot run is an error saying why."""
    if args.engine == "torch":
        return "torch", ""
    from ragstereo.data.formats import image_size
    from ragstereo.inference.onnx_predict import exported_graph, why_not

    graph, reason = exported_graph(folder)
    width, height = image_size(args.left, args.max_pixels)
    options = {"refine": args.refine, "bf16": args.bf16, "strip_rows": args.strip_rows, "scene": args.scene,
               "device": args.device, "scale": args.scale}
    why = why_not(options, graph, reason, height, width, quickest=args.engine == "auto")
    if why and args.engine == "onnxruntime":
        raise ValueError(f"--engine onnxruntime cannot run this: {why}")
    return ("torch", why) if why else (graph, "")


def saturation_hint(disp, reach: float, scale: float, share: float = 0.02) -> str:
    """A line for people when over ``share`` of the pixels answer near the largest disparity ``reach``
    (the pair likely holds larger ones), else empty."""
    near = float((disp >= 0.9 * reach).mean())
    if near <= share:
        return ""
    return (f"note: {100 * near:.1f} % of the pixels are within 10 % of the largest disparity this run can answer "
            f"({reach:g} px); if the pair holds larger ones, try --scale {scale / 2:g}\n")


def _path_note(model) -> str:
    """How a continual model chose its path for the last frame (empty for a one-path model)."""
    if not model.per_scene_paths:
        return ""
    route = model.last_route
    if model.selected is not None or route is None:
        return f", path of scene {model.scenes[model.selected]}"
    k = int(route.scene[0])
    errors = ", ".join(f"{name} {float(e):.4f}" for name, e in zip(model.scenes, route.errors[0]))
    note = f", routed to scene {model.scenes[k]} (reconstruction errors: {errors})"
    if bool(route.unknown[0]):
        note += (f"; the frame is unlike every known scene (calibrated error {float(route.z[0, k]):.1f} > "
                 f"{model.router().config.unknown_z}), answered with the closest path")
    return note


def _stream_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, required=True, help="model folder (or a run folder holding model/)")
    p.add_argument("--frames", type=Path, required=True,
                   help="a folder with left/ and right/ (optional disparity/), or a list file of "
                   "'left right [disparity [scene]]' lines (a folder holding frames.txt is read as one)")
    p.add_argument("--out", type=Path, required=True, help="output folder (created; must be empty or absent, or "
                   "hold a stream this command was interrupted in, which it continues)")
    p.add_argument("--window", type=number(int, at_least=1), help="majority window over the last routing decisions "
                   "(default: the model's router setting; 1: off)")
    p.add_argument("--scene", help="force the path of this scene instead of routing")
    p.add_argument("--router", help="which of the model's routers decides (default: its first, the Scene Router; "
                   "expert-gate: the plain autoencoders)")
    p.add_argument("--format", default="png", choices=["png", "pfm", "npy"], help="disparity file format")
    camera_options(p)
    p.add_argument("--skip-bad", action="store_true", help="record an unreadable frame in the summary and go on "
                   "(default: stop; the frames done are kept and the same command continues after them)")
    p.add_argument("--oracle", action="store_true", help="run each frame's labelled scene's path (the reference "
                   "for the routed error; the router still runs and its choices are recorded)")
    p.add_argument("--adapt", default="none", choices=["none", "mad", "full"], help="online adaptation on each "
                   "frame's photometric loss (MADNet): mad moves one sampled block of the path per frame, full "
                   "the whole path; the model in memory changes, the saved one never")
    p.add_argument("--adapt-lr", type=number(above=0, at_most=1), default=1e-4, help="Adam learning rate of --adapt")
    p.add_argument("--save", type=Path, help="with --adapt: write the adapted model to this new folder")
    device_option(p)


@command("stream", "continuous inference over a sequence of stereo frames, routed per frame")(_stream_options)
def cmd_stream(args: argparse.Namespace) -> int:
    from ragstereo.inference.api import stream

    device = resolve_device(args.device)
    s = stream(args.model, args.frames, args.out, device=device, scene=args.scene, router=args.router,
               window=args.window, fmt=args.format, oracle=args.oracle, skip_bad=args.skip_bad,
               camera=resolve_camera(args), edge_threshold=args.edge_threshold, adapt=args.adapt,
               adapt_lr=args.adapt_lr, save=args.save)
    if "adaptation" in s:
        a = s["adaptation"]
        print(f"adapted online ({a['mode']}, lr {a['lr']:g}) on {a['steps']} frames; MAD block "
              f"probabilities now {a['block_probabilities']}")
        if "saved" in a:
            print(f"adapted model: {a['saved']}")
    print(f"{s['frames']} frames -> {args.out} (disparity/, color/, frames.csv, summary.json)")
    for bad in s["skipped"]:
        print(f"skipped {bad['frame']}: {bad['reason']}")
    print("paths chosen: " + ", ".join(f"{k} {v}" for k, v in s["chosen"].items())
          + (f"; {s['unknown_frames']} frames unlike every known scene" if "unknown_frames" in s else ""))
    print(f"latency per frame: routing {s['route_ms']:.1f} ms + stereo {s['stereo_ms']:.1f} ms "
          f"(routing overhead {100 * s['routing_overhead']:.1f} %) on {device}")
    if "accuracy" in s and s.get("oracle"):
        print(f"oracle paths (each frame's labelled scene); the router chose right on {100 * s['accuracy_raw']:.1f} % "
              "of the frames")
    elif "accuracy" in s:
        print(f"routing accuracy {100 * s['accuracy']:.1f} % (window {s['window']}; per-frame decision "
              f"{100 * s['accuracy_raw']:.1f} %); {s['switches']} scene switches, followed after "
              f"{s['switch_delay_frames']:.2f} frames on average")
    if s.get("frames_of_unseen_scenes"):
        print(f"{s['frames_of_unseen_scenes']} frames are labelled with scenes the model never learned")
    if "epe" in s:
        print(f"EPE {s['epe']:.3f} px, D1 {100 * s['d1']:.2f} % over the frames with ground truth")
    return 0
