"""The embedded default: procedural multi-scene stereo with exact ground truth.

A scene is a weather style and a mix of road types. Each pair is rendered from its own seed
(derived from the benchmark seed, the scene and the pair index), so a pair is the same whatever
else is generated. :func:`write_scenes` stores the scenes in the DrivingStereo folder layout
with split lists, so the default benchmark goes through the real loader.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import time
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from tqdm import tqdm

from ragstereo.data import formats
from ragstereo.data.records import write_split_list
from ragstereo.data.synthetic.camera import apply_camera, sample_camera
from ragstereo.data.synthetic.labels import object_labels
from ragstereo.data.synthetic.dots import (DOT_KINDS, DOTS, DOTS_SURFACES, PHOTO_PLANES,  # noqa: F401 (re-exported)
                                           dots_pair)
from ragstereo.data.synthetic.render import Camera, disparity_from_depth, render_pair
from ragstereo.data.synthetic.weather import get_weather
from ragstereo.data.synthetic.worlds import build_world
from ragstereo.data.synthetic.worlds import turn_vehicles as turn_vehicles_of

log = logging.getLogger(__name__)

GENERATOR_VERSION = 4  # 3: the left view's depth map beside the disparity (images and disparities as in 2);
                       # 4: synthetic-dots planes over the whole range, steeper, no camera; new synthetic-dots-surfaces
LEFT_DIR, RIGHT_DIR, DISP_DIR = "left-image-half-size", "right-image-half-size", "disparity-map-half-size"
DEPTH_DIR = "depth-map-half-size"


@dataclass(frozen=True)
class SceneSpec:
    """A synthetic scene: its name, weather style and the road types its pairs are drawn from."""

    name: str
    weather: str
    road_types: tuple[str, ...]


@dataclass(frozen=True)
class RenderSize:
    """Image size and pairs per scene. Focal length scales with the width (DrivingStereo-like)."""

    height: int
    width: int
    train: int
    test: int

    def camera(self, zoom: float = 1.0) -> Camera:
        """The rig at this size; ``zoom`` multiplies the focal length (a narrower view at the same size)."""
        return Camera(height=self.height, width=self.width, focal=0.57 * self.width * zoom, baseline=0.54)


RENDER_SIZES = {
    "smoke": RenderSize(height=48, width=96, train=8, test=4),
    "cpu": RenderSize(height=120, width=264, train=100, test=25),
    "paper": RenderSize(height=400, width=881, train=400, test=100),
}
"""The procedural benchmarks' size per preset name (the presets take theirs from here)."""


def _pair_seed(seed: int, scene: str, index: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([seed, zlib.crc32(scene.encode()), index])


def render_stereo_pair(spec: SceneSpec, cam: Camera, seed: int, index: int,
                       labels: bool = False, turn_vehicles: bool = False) -> dict[str, np.ndarray]:
    """Render pair ``index`` of a scene.

    Returns ``left``/``right`` (styled, then through each camera's lens and sensor, (H, W, 3) in
    [0, 1]), ``left_clean``/``right_clean`` (as rendered, before weather and camera),
    ``disparity``/``valid`` of the left view, ``disparity_right``/``valid_right`` of the right
    view (for occlusion tests), ``depth`` of the left view and, with ``labels``, ``objects``: the KITTI
    labels of the cars, pedestrians and poles the left view sees
    (:func:`~ragstereo.data.synthetic.labels.object_labels`; none for dots). A scene of road type :data:`DOTS`
    or :data:`DOTS_SURFACES` alone has random-dot planes instead of a world (:data:`PHOTO_PLANES`: the planes
    painted with photographs)
    (:func:`~ragstereo.data.synthetic.dots.dots_pair`; no weather). With ``turn_vehicles`` the cars
    take headings of their own (:func:`~ragstereo.data.synthetic.worlds.turn_vehicles`, from a random
    stream of their own, so the rest of the world is the same as without).
    """
    seq = _pair_seed(seed, spec.name, index)
    if len(spec.road_types) == 1 and spec.road_types[0] in DOT_KINDS:
        return dots_pair(cam, seq, spec.road_types[0])
    world_rng, style_rng, left_rng, right_rng, camera_rng = (np.random.default_rng(s) for s in seq.spawn(5))
    road = spec.road_types[int(world_rng.integers(len(spec.road_types)))]
    camera_x = float(world_rng.uniform(-1.5, 1.5))
    world = build_world(road, world_rng, camera_x)
    if turn_vehicles:
        turn_vehicles_of(world, np.random.default_rng(seq.spawn(1)[0]))  # the sixth child: the five above are taken
    style = get_weather(spec.weather)
    params = style.sample(style_rng)
    light = params["lighting"]
    world.ambient, world.diffuse = light["ambient"], light["diffuse"]
    world.light, world.sky = light["light"], light["sky"]
    left, right = render_pair(world, cam, camera_x)
    disp, valid = disparity_from_depth(left.depth, cam)
    disp_r, valid_r = disparity_from_depth(right.depth, cam)
    camera = sample_camera(camera_rng)
    styled = [apply_camera(style.apply(view.image, view.depth, params, rng), camera, i, rng)
              for i, (view, rng) in enumerate(((left, left_rng), (right, right_rng)))]
    pair = {
        "left": np.clip(styled[0], 0.0, 1.0), "right": np.clip(styled[1], 0.0, 1.0),
        "left_clean": left.image, "right_clean": right.image,
        "disparity": disp, "valid": valid, "disparity_right": disp_r, "valid_right": valid_r,
        "depth": left.depth, "road_type": road,
    }
    if labels:
        pair["objects"] = object_labels(world, left, cam, camera_x)
    return pair


def _meta(specs: Sequence[SceneSpec], size: RenderSize, seed: int) -> dict:
    return {"generator_version": GENERATOR_VERSION, "seed": seed, "size": asdict(size),
            "scenes": [asdict(s) for s in specs], "layout": "drivingstereo"}


def is_complete(out: Path, specs: Sequence[SceneSpec], size: RenderSize, seed: int) -> bool:
    """True when ``out`` holds exactly this benchmark (``benchmark.json`` is written last)."""
    meta_path = Path(out) / "benchmark.json"
    if not meta_path.is_file():
        return False
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError:
        return False
    want = json.loads(json.dumps(_meta(specs, size, seed)))
    return all(meta.get(k) == v for k, v in want.items())


def write_scenes(out: str | os.PathLike, specs: Sequence[SceneSpec], size: RenderSize, seed: int = 0,
                 progress: bool = True, workers: int | None = None) -> Path:
    """Render every scene into ``out`` in the DrivingStereo layout and return ``out``.

    Layout: ``<out>/<scene>/{left-image-half-size,right-image-half-size,disparity-map-half-size}/
    NNNNNN.png`` and ``<out>/splits/<scene>_{train,test}.txt``; ``benchmark.json`` records the
    parameters and per-scene statistics. The scenes are written into a temporary sibling folder
    that is renamed into place at the end, so an interrupted run leaves nothing half-written at
    ``out``. An existing complete copy with the same parameters is kept as it is. Pairs render
    in ``workers`` processes (default: one per core); the result does not depend on it.
    """
    out = Path(out)
    if is_complete(out, specs, size, seed):
        log.info("synthetic benchmark already at %s", out)
        return out
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"{out} exists and does not hold this benchmark; choose an empty folder")
    jobs = [(spec, size, seed, i) for spec in specs for i in range(size.train + size.test)]
    start = time.perf_counter()
    # a concurrent render of the same benchmark (two runs started together) that lands first is kept
    with formats.staged_directory(out, finished=lambda p: is_complete(p, specs, size, seed)) as tmp:
        rows = _render(_write_pair, [(tmp, *job) for job in jobs], workers, progress, "make-synthetic", "pair")
        stats = {}
        for spec in specs:
            mine = [r for r in rows if r["scene"] == spec.name]
            names = [r["name"] for r in mine]
            write_split_list(tmp / "splits" / f"{spec.name}_train.txt", names[: size.train])
            write_split_list(tmp / "splits" / f"{spec.name}_test.txt", names[size.train:])
            stats[spec.name] = {f"mean_{k}": round(float(np.mean([r[k] for r in mine])), 4) for k in _STATS}
        meta = _meta(specs, size, seed)
        meta["statistics"] = stats
        meta["seconds"] = round(time.perf_counter() - start, 2)
        (tmp / "benchmark.json").write_text(json.dumps(meta, indent=2))
    return out


def _render(fn, jobs: list, workers: int | None, progress: bool, desc: str, unit: str) -> list:
    """``fn`` over ``jobs`` in ``workers`` spawned processes (default one per core, at most 8), in order."""
    workers = workers or min(os.cpu_count() or 1, 8)
    rows = []
    with tqdm(total=len(jobs), desc=desc, unit=unit, disable=not progress) as bar:
        if workers > 1:
            with multiprocessing.get_context("spawn").Pool(workers) as pool:
                for row in pool.imap(fn, jobs, chunksize=2):
                    rows.append(row)
                    bar.update(1)
        else:
            for job in jobs:
                rows.append(fn(job))
                bar.update(1)
    return rows


_STATS = ("disparity", "occluded", "brightness", "contrast", "sky")


def _write_pair(job) -> dict:
    root, spec, size, seed, index = job
    pair = render_stereo_pair(spec, size.camera(), seed, index)
    name = f"{index:06d}.png"
    formats.write_image(root / spec.name / LEFT_DIR / name, pair["left"])
    formats.write_image(root / spec.name / RIGHT_DIR / name, pair["right"])
    formats.write_kitti_disparity(root / spec.name / DISP_DIR / name, pair["disparity"], pair["valid"])
    formats.write_kitti_depth(root / spec.name / DEPTH_DIR / name, pair["depth"], pair["valid"])
    occ = occlusion_mask(pair["disparity"], pair["valid"], pair["disparity_right"])
    luma = pair["left"] @ np.array([0.299, 0.587, 0.114])
    valid = pair["valid"]
    return {"scene": spec.name, "name": f"{spec.name}/{LEFT_DIR}/{name}",
            "disparity": float(pair["disparity"][valid].mean()), "occluded": float(occ[valid].mean()),
            "brightness": float(luma.mean()), "contrast": float(luma.std()), "sky": float(1.0 - valid.mean())}


def occlusion_mask(disp_left: np.ndarray, valid_left: np.ndarray, disp_right: np.ndarray,
                   tolerance: float = 0.5) -> np.ndarray:
    """Left pixels whose match x - d in the right view is hidden or out of the image.

    A left pixel is occluded when the right view, at the matching column, sees a surface nearer
    than the pixel's own (its disparity there exceeds the pixel's by more than ``tolerance``).
    """
    h, w = disp_left.shape
    xs = np.arange(w)[None, :] - disp_left
    inside = (xs >= 0) & (xs <= w - 1)
    x0 = np.clip(np.floor(xs).astype(np.int64), 0, w - 1)
    x1 = np.clip(x0 + 1, 0, w - 1)
    rows = np.arange(h)[:, None]
    seen = np.maximum(disp_right[rows, x0], disp_right[rows, x1])
    return valid_left & (~inside | (seen > disp_left + tolerance))


STREAM_DIR, STREAM_LIST = "stream", "frames.txt"
STREAM_OFFSET = 1_000_000  # stream frames use pair indices no train or test pair uses


def stream_schedule(specs: Sequence[SceneSpec], frames: int, switch_every: int, seed: int) -> list[str]:
    """The scene of each frame: segments of ``switch_every`` frames, each in another scene than the last."""
    if frames < 1 or switch_every < 1:
        raise ValueError("a stream needs at least one frame and a segment of at least one frame")
    rng = np.random.default_rng([seed, 7])
    names, scenes = [s.name for s in specs], []
    while len(scenes) < frames:
        choices = [n for n in names if not scenes or n != scenes[-1]] or names
        scenes += [choices[int(rng.integers(len(choices)))]] * switch_every
    return scenes[:frames]


def write_stream(out: str | os.PathLike, specs: Sequence[SceneSpec], size: RenderSize, seed: int = 0,
                 frames: int = 40, switch_every: int = 5, progress: bool = True, workers: int | None = None) -> Path:
    """Render a test stream whose scene switches every ``switch_every`` frames into ``out/stream``.

    Layout: ``stream/{left,right,disparity}/NNNNNN.png`` and ``stream/frames.txt`` with one
    line per frame, ``left right disparity scene`` relative to ``stream/``. Frames are new
    renders (pair indices above every train and test pair). Written into a temporary folder and
    renamed into place; an existing stream with the same parameters is kept.
    """
    root = Path(out) / STREAM_DIR
    meta = {"generator_version": GENERATOR_VERSION, "seed": seed, "size": asdict(size), "frames": frames,
            "switch_every": switch_every, "scenes": [asdict(s) for s in specs]}
    meta = json.loads(json.dumps(meta))
    if (root / "stream.json").is_file() and json.loads((root / "stream.json").read_text()) == meta:
        return root
    schedule = stream_schedule(specs, frames, switch_every, seed)
    by_name = {s.name: s for s in specs}
    with formats.staged_directory(root, replace=True, owned=_stream_files) as tmp:
        jobs = [(tmp, by_name[scene], size, seed, STREAM_OFFSET + k, k) for k, scene in enumerate(schedule)]
        _render(_write_stream_frame, jobs, workers, progress, "stream", "frame")
        lines = [f"left/{k:06d}.png right/{k:06d}.png disparity/{k:06d}.png {scene}\n"
                 for k, scene in enumerate(schedule)]
        (tmp / STREAM_LIST).write_text("".join(lines))
        (tmp / "stream.json").write_text(json.dumps(meta, indent=2))
    return root


def _stream_files(root: Path) -> set[str]:
    """The files an earlier ``write_stream`` wrote into ``root`` (by its frame list)."""
    try:
        lines = (root / STREAM_LIST).read_text().splitlines()
    except (OSError, UnicodeDecodeError):
        return set()
    return {STREAM_LIST, "stream.json"} | {p for line in lines for p in line.split()[:3]}


def _write_stream_frame(job) -> None:
    root, spec, size, seed, index, k = job
    pair = render_stereo_pair(spec, size.camera(), seed, index)
    name = f"{k:06d}.png"
    formats.write_image(root / "left" / name, pair["left"])
    formats.write_image(root / "right" / name, pair["right"])
    formats.write_kitti_disparity(root / "disparity" / name, pair["disparity"], pair["valid"])
