"""Continuous inference over a sequence of stereo frames, with the Scene Router choosing the path.

A frame source is a folder with ``left/`` and ``right/`` sub-folders (pairs matched by file name;
an optional ``disparity/`` with KITTI-style PNGs is read as ground truth) or a list file with one
frame per line, ``left right [disparity [scene]]``, paths relative to the list file (a folder
holding ``frames.txt`` is read as that list). With ground truth the per-frame EPE and D1 are
recorded; with scene labels, whether the routing was right.

The optional majority window smooths the routing decision over the last frames. It costs no
measurable compute, but after a scene switch the path follows only once the new scene holds the
majority of the window: up to ``window // 2`` frames late.
"""

from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ragstereo.core.files import make_folder, open_append, write_text
from ragstereo.data import formats
from ragstereo.data.records import IMAGE_SUFFIXES, LayoutError
from ragstereo.core.locks import LOCK_FILES, folder_lock
from ragstereo.inference.tiling import check_size, finite_answer
from ragstereo.tasks.metrics import d1_all, epe
from ragstereo.router.router import majority

FRAME_LIST = "frames.txt"


@dataclass(frozen=True)
class Frame:
    name: str
    left: Path
    right: Path
    disparity: Path | None = None
    scene: str | None = None


def read_frames(source: str | os.PathLike) -> list[Frame]:
    """The frames of a folder or list file (see the module docstring); every file must exist."""
    source = Path(source)
    if source.is_dir() and (source / FRAME_LIST).is_file():
        source = source / FRAME_LIST
    if source.is_dir():
        frames = _folder_frames(source)
    elif source.is_file():
        frames = _list_frames(source)
    else:
        raise LayoutError(f"{source}: no such folder or frame list")
    if not frames:
        raise LayoutError(f"{source}: no frames")
    names: dict[str, Frame] = {}
    for f in frames:  # a frame's outputs are named by it: two frames of one name would share them
        if f.name in names:
            raise LayoutError(f"{source}: {names[f.name].left.name} and {f.left.name} would both write the outputs "
                              f"of frame {f.name!r}; rename one")
        names[f.name] = f
    for f in frames:
        for path in (f.left, f.right) + ((f.disparity,) if f.disparity else ()):
            if not path.is_file():
                raise LayoutError(f"{source}: frame {f.name} names {path}, which does not exist")
    return frames


def _folder_frames(root: Path) -> list[Frame]:
    left, right = root / "left", root / "right"
    if not left.is_dir() or not right.is_dir():
        raise LayoutError(f"{root}: a frame folder holds left/ and right/ (or a {FRAME_LIST} list)")
    names = sorted(p.name for p in left.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    missing = [n for n in names if not (right / n).is_file()]
    if missing:
        raise LayoutError(f"{right}: no right image for {missing[0]} (and {len(missing) - 1} more)")
    disp = root / "disparity"
    return [Frame(Path(n).stem, left / n, right / n, disp / n if (disp / n).is_file() else None) for n in names]


def _list_frames(path: Path) -> list[Frame]:
    frames = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        cols = line.split()
        if not cols or cols[0].startswith("#"):
            continue
        if not 2 <= len(cols) <= 4:
            raise LayoutError(f"{path}:{number}: expected 'left right [disparity [scene]]', got {line!r}")
        paths = [path.parent / c for c in cols[:3]]
        frames.append(Frame(f"{len(frames):06d}", paths[0], paths[1], paths[2] if len(cols) > 2 else None,
                            cols[3] if len(cols) > 3 else None))
    return frames


def _timed(fn, device: torch.device):
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    start = time.perf_counter()
    value = fn()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return value, 1000 * (time.perf_counter() - start)


PROGRESS = "progress.jsonl"  # the settings, then one row per finished frame: what a resume continues from


def infer_stream(model, frames: list[Frame], out: str | os.PathLike, device: torch.device, window: int = 1,
                 fmt: str = "png", progress: bool = True, oracle: bool = False, skip_bad: bool = False,
                 settings: dict | None = None, camera=None, edge_threshold: float = 1.0, adapter=None) -> dict:
    """Disparity of every frame into ``out/disparity`` (and colourised into ``out/color``),
    ``out/frames.csv`` per frame and ``out/summary.json``; returns the summary.

    ``model`` is a :class:`ragstereo.inference.model.ContinualModel` (what ``load_model`` returns); one with
    routers and no forced scene is routed; with ``oracle`` each frame runs the path of its labelled
    scene (the reference the routed error is compared with; every frame needs a known scene label).

    Frames are written as they finish, each recorded in ``out/progress.jsonl`` after its files, so
    an interrupted stream keeps its frames and the same call (same frames, window, format, oracle
    and ``settings``, the caller's description of the model) continues after the last one.
    ``skip_bad`` records an unreadable frame in the summary and goes on instead of stopping. With a
    :class:`ragstereo.inference.geometry.StereoCamera`, each frame's metric depth goes to ``out/depth`` (.npy, metres)
    and its point cloud to ``out/points`` (.ply, without flying pixels beyond ``edge_threshold`` px).
    With an :class:`ragstereo.inference.adaptation.OnlineAdapter` every frame also adapts the model in memory
    (its loss and block go into the row; such a stream cannot be continued after an interruption,
    since the adapted weights are not kept between frames on disk).
    """
    if window < 1:
        raise ValueError("the majority window is at least 1 frame")
    scenes = model.paths
    if oracle:
        missing = [f.name for f in frames if f.scene not in scenes]
        if missing or not model.per_scene_paths:
            raise ValueError(f"the oracle path needs every frame labelled with a scene the model knows "
                             f"({len(missing)} frames are not)")
    out = Path(out)
    identity = {"frames": [f.name for f in frames], "window": window, "format": fmt, "oracle": oracle,
                "routed": model.routed, "settings": settings or {},
                "camera": None if camera is None else [camera.focal, camera.baseline, camera.doffs, edge_threshold],
                "adapt": adapter.mode if adapter is not None else "none"}
    with folder_lock(out, "stream folder"):
        rows = _resume_rows(out, identity)
        if rows and adapter is not None:
            raise ValueError(f"{out} holds an interrupted adapting stream; its adapted weights are gone, so it "
                             "cannot be continued: choose a new --out")
        done = {r["frame"] for r in rows}
        raw = [scenes.index(r["routed"]) for r in rows if "routed" in r] if model.routed else []
        for sub in ("disparity", "color") + (("depth", "points") if camera is not None else ()):
            make_folder(out / sub, out)
        with open_append(out / PROGRESS) as log, torch.inference_mode(adapter is None):
            for frame in tqdm(frames, desc="stream", unit="frame", disable=not progress):
                if frame.name in done:
                    continue
                try:
                    row, disparity = _stream_frame(model, frame, out, device, raw, window, fmt, oracle, adapter)
                    if camera is not None:
                        _write_depth(out, frame, disparity, camera, edge_threshold, row)
                except formats.FormatError as exc:
                    if not skip_bad:
                        raise
                    row = {"frame": frame.name, "left": str(frame.left), "skipped": str(exc)}
                rows.append(row)
                log.write(json.dumps(row) + "\n")
                log.flush()
        return _finish(out, rows, scenes, window if model.routed else None, oracle)


def _finish(out: Path, rows: list[dict], scenes: list[str], window: int | None, oracle: bool) -> dict:
    """``frames.csv`` and ``summary.json`` of a finished stream; the progress record goes."""
    finished = [r for r in rows if "skipped" not in r]
    summary = summarise_stream(finished, scenes, window)
    summary["oracle"] = oracle
    summary["skipped"] = [{"frame": r["frame"], "reason": r["skipped"]} for r in rows if "skipped" in r]
    with formats.atomic_path(out / "frames.csv") as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, list(dict.fromkeys(c for r in finished for c in r)))
        writer.writeheader()
        writer.writerows(finished)
    with formats.atomic_path(out / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    (out / PROGRESS).unlink()
    return summary


def _resume_rows(out: Path, identity: dict) -> list[dict]:
    """The rows of the frames an interrupted stream into ``out`` finished ([] for a new folder)."""
    progress = out / PROGRESS
    if not progress.is_file():
        if out.exists() and any(p.name not in LOCK_FILES for p in out.iterdir()):
            raise FileExistsError(f"{out} is not empty and holds no interrupted stream; choose a new --out")
        out.mkdir(parents=True, exist_ok=True)
        write_text(progress, json.dumps(identity) + "\n")
        return []
    entries = []
    for line in progress.read_text().splitlines():
        try:
            entries.append(json.loads(line))
        except json.JSONDecodeError:  # a row cut short by a crash: that frame and any after it run again
            write_text(progress, "".join(json.dumps(e) + "\n" for e in entries))
            break
    saved, rows = (entries[0] if entries else {}), entries[1:]
    if saved != identity:
        changed = sorted(k for k in set(saved) | set(identity) if saved.get(k) != identity.get(k))
        raise ValueError(f"{out} holds an interrupted stream with other {', '.join(changed)}; continue it with the "
                         "same command or choose a new --out")
    return rows


def _write_depth(out: Path, frame: Frame, disparity: np.ndarray, camera, edge_threshold: float, row: dict) -> None:
    from ragstereo.inference.geometry import write_depth_and_points

    done = write_depth_and_points(out / "depth" / f"{frame.name}.npy", out / "points" / f"{frame.name}.ply",
                                  disparity, formats.read_image(frame.left), camera, edge_threshold)
    row.update({"points": done["points"], "flying_pixels": done["flying_pixels"]})


def _stream_frame(model, frame: Frame, out: Path, device: torch.device, raw: list[int], window: int,
                  fmt: str, oracle: bool, adapter=None) -> tuple[dict, np.ndarray]:
    """Route (when the model routes) and run one frame; write its files; return its row and disparity."""
    scenes = model.paths
    to_t = lambda im: torch.from_numpy(np.ascontiguousarray(im.transpose(2, 0, 1)))[None].to(device)
    left, right = to_t(formats.read_image(frame.left)), to_t(formats.read_image(frame.right))
    if left.shape != right.shape:
        raise formats.FormatError(frame.left, "left and right images differ in size")
    check_size(model.config, *left.shape[2:], None)
    row = {"frame": frame.name, "left": str(frame.left)}
    if model.routed:
        with torch.no_grad():
            route, route_ms = _timed(lambda: model.route(left), device)
        raw.append(int(route.scene[0]))
        k = scenes.index(frame.scene) if oracle else majority(raw, window)
        row.update({f"error_{s}": round(float(e), 6) for s, e in zip(scenes, route.errors[0])})
        row.update({f"z_{s}": round(float(z), 3) for s, z in zip(scenes, route.z[0])})
        row["unknown"] = int(bool(route.unknown[0]))
    else:
        k, route_ms = model.selected, 0.0
    if adapter is not None:  # the prediction, then one adaptation step on its photometric loss
        (disp, adapted), stereo_ms = _timed(lambda: adapter(left, right, k), device)
        row.update(adapted)
    else:
        disp, stereo_ms = _timed(lambda: model(left, right, k if model.routed else None), device)
    row.update({"routed": scenes[raw[-1]] if model.routed else scenes[k], "scene": scenes[k],
                "route_ms": round(route_ms, 2), "stereo_ms": round(stereo_ms, 2),
                "total_ms": round(route_ms + stereo_ms, 2)})
    d = np.clip(finite_answer(disp[0].float().cpu().numpy(), "adapt_lr" if adapter is not None else None), 0.0, None)
    formats.write_disparity(out / "disparity" / f"{frame.name}.{fmt}", d, fmt=fmt)
    formats.write_color_disparity(out / "color" / f"{frame.name}.png", d, max_disp=model.config.maxdisp)
    if frame.disparity is not None:
        gt, valid = formats.read_kitti_disparity(frame.disparity)
        if valid.any():
            row["epe"] = round(epe(d, gt, valid), 4)
            row["d1"] = round(d1_all(d, gt, valid), 4)
            make_folder(out / "error", out)
            formats.write_png(out / "error" / f"{frame.name}.png", formats.colorize_error(d, gt, valid))
    if frame.scene is not None:
        row["true_scene"] = frame.scene
    return row, d


def summarise_stream(rows: list[dict], scenes: list[str], window: int | None) -> dict:
    """Counts, latencies, and where the frames carry them, routing accuracy, switch delay and error."""
    n = len(rows)
    mean = lambda key: float(np.mean([r[key] for r in rows])) if n else float("nan")
    summary = {"frames": n, "scenes": scenes, "window": window,
               "chosen": {s: sum(r["scene"] == s for r in rows) for s in scenes},
               "route_ms": mean("route_ms"), "stereo_ms": mean("stereo_ms"), "total_ms": mean("total_ms")}
    summary["routing_overhead"] = summary["route_ms"] / summary["stereo_ms"] if summary["stereo_ms"] else 0.0
    if window is not None:
        summary["unknown_frames"] = sum(r["unknown"] for r in rows)
    labelled = [r for r in rows if r.get("true_scene") in scenes]  # frames of scenes the model knows
    unseen = sum(1 for r in rows if "true_scene" in r and r["true_scene"] not in scenes)
    if unseen:
        summary["frames_of_unseen_scenes"] = unseen
    if labelled:
        summary["accuracy_raw"] = float(np.mean([r["routed"] == r["true_scene"] for r in labelled]))
        summary["accuracy"] = float(np.mean([r["scene"] == r["true_scene"] for r in labelled]))
        delays = []
        for i in range(1, len(labelled)):
            if labelled[i]["true_scene"] != labelled[i - 1]["true_scene"]:
                j = i
                while j < len(labelled) and labelled[j]["scene"] != labelled[j]["true_scene"] \
                        and labelled[j]["true_scene"] == labelled[i]["true_scene"]:
                    j += 1
                delays.append(j - i)
        summary["switches"] = len(delays)
        summary["switch_delay_frames"] = float(np.mean(delays)) if delays else 0.0
    if any("epe" in r for r in rows):
        summary["epe"] = float(np.mean([r["epe"] for r in rows if "epe" in r]))
        summary["d1"] = float(np.mean([r["d1"] for r in rows if "d1" in r]))
    return summary
