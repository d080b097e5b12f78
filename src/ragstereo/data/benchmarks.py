"""Named task streams: ordered scenes, each with train / val / test records.

A synthetic benchmark is rendered on first use into a cache folder (``$RAGSTEREO_CACHE`` or
``~/.cache/ragstereo``; or the ``data_root`` given) and read back through the DrivingStereo
layout. A real benchmark reads ``data_root``; the cross-dataset stream expects one sub-folder
per dataset under it (``kitti-stereo/``, ``drivingstereo/``, ``kitti-raw/``, ``cityscapes/``).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field, replace
from typing import Callable
from pathlib import Path

from ragstereo.data.layouts import get_layout
from ragstereo.data.realdata import ensure_motorcycle
from ragstereo.data.records import StereoRecord, seeded_split
from ragstereo.data.synthetic import GENERATOR_VERSION, RENDER_SIZES, SceneSpec, is_complete, write_scenes


@dataclass(frozen=True)
class SceneRef:
    """Scene ``scene`` of dataset layout ``layout``, read from ``<data_root>/<subdir>``."""

    name: str
    layout: str
    scene: str
    subdir: str = ""
    resize: tuple[int, int] | None = None  # evaluate at this (H, W) instead of the files' size


@dataclass(frozen=True)
class BenchmarkSpec:
    name: str
    description: str
    scenes: tuple[SceneRef, ...]
    synthetic: tuple[SceneSpec, ...] | None = None  # rendered on first use when set
    prepare: Callable[[Path], Path] | None = None   # writes shipped data into the cache on first use
    max_disparity: int | None = None  # the largest disparity of its pairs at the evaluated size (None: the
                                      # preset network's maxdisp, which procedural renders respect)
    objects: tuple[SceneSpec, ...] | None = None  # procedural KITTI object sets, rendered on first use, each in
                                                  # <root>/<its name>/ (the scenes' subdir)
    zoom: float = 1.0  # the object sets' focal length over the stereo benchmarks' (OBJECT_ZOOM)


@dataclass
class Scene:
    """One task of a stream. ``val`` is held out of the dataset's training split, never test."""

    name: str
    train: list[StereoRecord]
    val: list[StereoRecord]
    test: list[StereoRecord]
    meta: dict = field(default_factory=dict)


TaskStream = list[Scene]

_MIXED_ROADS = ("open-road", "city", "residential", "campus")
OBJECT_ZOOM = 2.0
"""The object sets' camera has twice the focal length of the stereo benchmarks' (49 degrees across instead
of 82; KITTI's centre 630 columns at the cpu preset's 264): a car's disparity and size double while the
ground's largest disparity, B (v - cy) / camera height, stays where it was (21 px at the cpu preset). At
focal 150 px a car at the sets' median 32 m is 10 px tall at 2.5 px of disparity, where half a pixel of
error is 6 m of depth; KITTI's rig (focal 721 px) sees the same car at 12 px of disparity."""
_WEATHERS = ("cloudy", "foggy", "rainy", "sunny")


def _ds(names, layout, subdir=""):
    return tuple(SceneRef(n, layout, n, subdir) for n in names)


BENCHMARKS: dict[str, BenchmarkSpec] = {b.name: b for b in (
    BenchmarkSpec("synthetic-weather", "procedural driving, weather changes: cloudy -> foggy -> rainy -> sunny",
                  _ds(_WEATHERS, "drivingstereo"),
                  tuple(SceneSpec(w, w, _MIXED_ROADS) for w in _WEATHERS)),
    BenchmarkSpec("synthetic-roads", "procedural driving, road type changes: open road -> city -> residential "
                  "-> campus (clear weather)",
                  tuple(SceneRef(r, "drivingstereo", r) for r in _MIXED_ROADS),
                  tuple(SceneSpec(r, "neutral", (r,)) for r in _MIXED_ROADS)),
    BenchmarkSpec("synthetic-overlap", "procedural driving whose scenes overlap in appearance: overcast -> mist -> "
                  "bright -> fog (cloudy-to-sunny and clear-to-fog blends with shared weight bands, time-of-day "
                  "gain per frame; the router study's hard stream)",
                  _ds(("overcast", "mist", "bright", "fog"), "drivingstereo"),
                  tuple(SceneSpec(w, w, _MIXED_ROADS) for w in ("overcast", "mist", "bright", "fog"))),
    BenchmarkSpec("synthetic-night", "procedural driving at night (headlights, sensor noise): a scene none of the "
                  "other streams has, for learning or adapting to an unseen scene",
                  (SceneRef("night", "drivingstereo", "night"),), (SceneSpec("night", "night", _MIXED_ROADS),)),
    BenchmarkSpec("synthetic-flying", "procedural pretraining pairs, SceneFlow FlyingThings3D's role: 15-40 "
                  "textured boxes at random depths (disparities roughly uniform over the range) in front of a far "
                  "wall, any weather",
                  (SceneRef("flying", "drivingstereo", "flying"),), (SceneSpec("flying", "any", ("flying",)),)),
    BenchmarkSpec("synthetic-flying-planes", "synthetic-flying's boxes, plus a floor at a random height below the "
                  "camera (near floors with large disparities, as in rooms) and 4-12 flat rectangles slanted up to 75 "
                  "degrees (disparity gradients the boxes' fronts lack)",
                  (SceneRef("flying-planes", "drivingstereo", "flying-planes"),),
                  (SceneSpec("flying-planes", "any", ("flying-planes",)),)),
    BenchmarkSpec("synthetic-dots", "random-dot pairs of random planes (a slanted background and 0-4 slanted "
                  "rectangles, disparities spread over the range): no scene to recognise, only matching explains them",
                  (SceneRef("dots", "drivingstereo", "dots"),), (SceneSpec("dots", "neutral", ("dots",)),)),
    BenchmarkSpec("synthetic-dots-surfaces", "synthetic-dots' planes, each with dots of its own blur, brightness "
                  "and contrast (faint ones too), each view through its own camera: after synthetic-dots",
                  (SceneRef("dots", "drivingstereo", "dots"),), (SceneSpec("dots", "neutral", ("dots-surfaces",)),)),
    BenchmarkSpec("synthetic-photo-planes", "synthetic-dots' planes, each a crop of a photograph (scikit-image's, "
                  "zoomed, turned and tinted; extra ragstereo[realdata]), each view through its own camera: surfaces "
                  "with the edges, gradients and flat patches of real ones",
                  (SceneRef("photo", "drivingstereo", "photo"),), (SceneSpec("photo", "neutral", ("photo-planes",)),)),
    BenchmarkSpec("synthetic-repeat", "procedural driving whose weathers recur: cloudy-1 -> rainy-1 -> cloudy-2 -> "
                  "rainy-2 (each weather's first visit on open roads and in the city, its second in residential "
                  "streets and on campus: the task-order study's repetition)",
                  _ds(("cloudy-1", "rainy-1", "cloudy-2", "rainy-2"), "drivingstereo"),
                  (SceneSpec("cloudy-1", "cloudy", ("open-road", "city")),
                   SceneSpec("rainy-1", "rainy", ("open-road", "city")),
                   SceneSpec("cloudy-2", "cloudy", ("residential", "campus")),
                   SceneSpec("rainy-2", "rainy", ("residential", "campus")))),
    BenchmarkSpec("synthetic-proxy", "procedural driving in neutral style with ground truth (the proxy source "
                  "for self-supervised growth, like SceneFlow Driving)",
                  (SceneRef("proxy", "drivingstereo", "proxy"),),
                  (SceneSpec("proxy", "neutral", _MIXED_ROADS),)),
    BenchmarkSpec("synthetic-objects", "procedural driving with KITTI object labels (cars at varied headings, "
                  "pedestrians, poles), one world set split in three: kitti-1 -> kitti-2 -> kitti-3 (the paper's "
                  "continual 3D detection protocol on KITTI's training set; the default of --task detection)",
                  _ds(("kitti-1", "kitti-2", "kitti-3"), "kitti-object", "objects"),
                  objects=(SceneSpec("objects", "any", _MIXED_ROADS),), zoom=OBJECT_ZOOM),
    BenchmarkSpec("synthetic-objects-weather", "synthetic-objects' labels in the weather stream: cloudy -> foggy -> "
                  "rainy -> sunny, an object set per weather (the detection task on the embedded benchmark's scenes)",
                  tuple(SceneRef(w, "kitti-object", "all", w) for w in _WEATHERS),
                  objects=tuple(SceneSpec(w, w, _MIXED_ROADS) for w in _WEATHERS), zoom=OBJECT_ZOOM),
    BenchmarkSpec("kitti-object", "KITTI's 3D object training set in three folds: kitti-1 -> kitti-2 -> kitti-3 "
                  "(the paper's section 7.2)", _ds(("kitti-1", "kitti-2", "kitti-3"), "kitti-object")),
    BenchmarkSpec("drivingstereo-weather", "DrivingStereo: cloudy -> foggy -> rainy -> sunny",
                  _ds(_WEATHERS, "drivingstereo")),
    BenchmarkSpec("kitti-raw-roads", "KITTI raw: residential -> city -> road -> campus",
                  _ds(("residential", "city", "road", "campus"), "kitti-raw")),
    BenchmarkSpec("vkitti2-scenes", "Virtual KITTI 2: scene01 -> scene02 -> scene06 -> scene18 -> scene20",
                  _ds(("scene01", "scene02", "scene06", "scene18", "scene20"), "vkitti2")),
    BenchmarkSpec("cityscapes-cities", "CityScapes: bremen -> dusseldorf -> hamburg -> strasbourg",
                  _ds(("bremen", "dusseldorf", "hamburg", "strasbourg"), "cityscapes")),
    BenchmarkSpec("middlebury-motorcycle", "Middlebury 2014 Motorcycle (scikit-image's quarter-size copy), one "
                  "test pair evaluated at 250 x 370, where its disparities (up to 30 px) fit the cpu preset's maxdisp",
                  (SceneRef("motorcycle", "middlebury", "motorcycle", resize=(250, 370)),), prepare=ensure_motorcycle,
                  max_disparity=30),
    BenchmarkSpec("middlebury-motorcycle-full", "the Motorcycle pair at the size scikit-image ships, 500 x 741 "
                  "(disparities up to 60 px)",
                  (SceneRef("motorcycle", "middlebury", "motorcycle"),), prepare=ensure_motorcycle, max_disparity=60),
    BenchmarkSpec("middlebury-motorcycle-quarter", "the Motorcycle pair at 125 x 185 (disparities up to 15 px)",
                  (SceneRef("motorcycle", "middlebury", "motorcycle", resize=(125, 185)),), prepare=ensure_motorcycle,
                  max_disparity=15),
    BenchmarkSpec("cross-dataset", "KITTI 2012/2015 -> DrivingStereo cloudy -> KITTI raw campus -> "
                  "CityScapes bremen (the paper's cross-dataset stream)",
                  (SceneRef("kitti", "kitti-stereo", "kitti", "kitti-stereo"),
                   SceneRef("drivingstereo-cloudy", "drivingstereo", "cloudy", "drivingstereo"),
                   SceneRef("kitti-raw-campus", "kitti-raw", "campus", "kitti-raw"),
                   SceneRef("cityscapes-bremen", "cityscapes", "bremen", "cityscapes"))),
)}


PRETRAINING_SOURCES = ("synthetic-flying", "synthetic-flying-planes", "synthetic-dots", "synthetic-dots-surfaces",
                       "synthetic-photo-planes")
"""The benchmarks ``ragstereo pretrain`` trains on, the default first (the shipped pretraining is
``synthetic-dots``, then ``synthetic-dots-surfaces`` twice: docs/results.md, "The pretrained base")."""


def get_benchmark(name: str) -> BenchmarkSpec:
    try:
        return BENCHMARKS[name]
    except KeyError:
        raise ValueError(f"unknown benchmark {name!r}; known: {sorted(BENCHMARKS)}") from None


def cache_dir() -> Path:
    return Path(os.environ.get("RAGSTEREO_CACHE", Path.home() / ".cache" / "ragstereo"))


def synthetic_root(name: str, preset: str, seed: int, pairs: int | None = None) -> Path:
    """Where the cache keeps a procedural benchmark (``pairs``: a copy with that many training pairs; a
    zoomed camera is part of the name, so that a render of another focal length is never reused)."""
    size = "" if pairs is None else f"{pairs}pairs-"
    zoom = get_benchmark(name).zoom if name in BENCHMARKS else 1.0
    lens = "" if zoom == 1.0 else f"-zoom{zoom:g}"
    return cache_dir() / "synthetic" / f"{name}-{preset}-{size}seed{seed}{lens}-v{GENERATOR_VERSION}"


def ensure_synthetic(name: str, preset: str = "cpu", seed: int = 0, data_root: str | os.PathLike | None = None,
                     progress: bool = True) -> Path:
    """Render the synthetic benchmark unless a complete copy is already there; return its root.

    A ``data_root`` that already holds a rendered benchmark (``benchmark.json``) is used as it
    is; otherwise the benchmark is rendered there (or into the cache) at the preset's size.
    """
    spec = get_benchmark(name)
    if spec.synthetic is None:
        raise ValueError(f"benchmark {name!r} is not synthetic; pass --data-root")
    if data_root is not None and (Path(data_root) / "benchmark.json").is_file():
        return Path(data_root)  # rendered before, perhaps with its own --size/--pairs: read it as it is
    root = Path(data_root) if data_root else synthetic_root(name, preset, seed)
    if preset not in RENDER_SIZES:
        raise ValueError(f"unknown preset {preset!r}; known: {sorted(RENDER_SIZES)}")
    size = RENDER_SIZES[preset]
    if not is_complete(root, spec.synthetic, size, seed):
        if data_root is None and root.exists():  # a stale or partial cache entry: ours to replace
            shutil.rmtree(root)
        write_scenes(root, spec.synthetic, size, seed, progress=progress)
    return root


def ensure_objects(name: str, preset: str = "cpu", seed: int = 0, data_root: str | os.PathLike | None = None,
                   progress: bool = True) -> Path:
    """The procedural object sets of benchmark ``name``: ``data_root`` when it holds them, else the cache's
    copy, each set rendered first (the preset's train + test pairs for every scene that reads it: three
    folds' worth for synthetic-objects) unless it is there whole."""
    from ragstereo.data.synthetic.objects import write_object_set

    spec = get_benchmark(name)
    if preset not in RENDER_SIZES:
        raise ValueError(f"unknown preset {preset!r}; known: {sorted(RENDER_SIZES)}")
    root = Path(data_root) if data_root else synthetic_root(name, preset, seed)
    size = RENDER_SIZES[preset]
    for world in spec.objects:
        folder = root / world.name
        if (folder / "training").is_dir():  # written whole or not at all
            continue
        if folder.exists():
            if data_root is not None:
                raise FileExistsError(f"{folder} holds something other than an object set; choose another --data-root")
            shutil.rmtree(folder)
        scenes = sum(ref.subdir == world.name for ref in spec.scenes)
        write_object_set(folder, world, size, seed, frames=scenes * (size.train + size.test), progress=progress,
                         zoom=spec.zoom)
    return root


OBJECT_PRETRAINING = "synthetic-objects"  # the worlds a detector is pretrained on (``ragstereo pretrain --task detection``)
OBJECT_PRETRAINING_SEEDS = 1000  # their render seed's offset: the benchmark renders its worlds with the run's seed


def object_pretraining_source(preset: str, seed: int, frames: int | None = None, progress: bool = True) -> Scene:
    """One scene of ``frames`` procedural frames with KITTI object labels (default: the preset's three folds'
    worth) from worlds of :data:`OBJECT_PRETRAINING`'s kind rendered with the seed ``seed +``
    :data:`OBJECT_PRETRAINING_SEEDS`, so that no frame of the benchmark at any run's seed is among them;
    90 % of the frames train (a tenth of those validate), the rest are left out."""
    from ragstereo.data.synthetic.objects import write_object_set

    spec, size = get_benchmark(OBJECT_PRETRAINING), RENDER_SIZES.get(preset)
    if size is None:
        raise ValueError(f"unknown preset {preset!r}; known: {sorted(RENDER_SIZES)}")
    world, render_seed = spec.objects[0], seed + OBJECT_PRETRAINING_SEEDS
    frames = frames or len(spec.scenes) * (size.train + size.test)
    root = synthetic_root(OBJECT_PRETRAINING, preset, render_seed, frames)
    if not (root / world.name / "training").is_dir():  # written whole or not at all
        if root.exists():
            shutil.rmtree(root)
        write_object_set(root / world.name, world, replace(size, train=frames, test=0), render_seed,
                         progress=progress, zoom=spec.zoom)
    split = get_layout("kitti-object").scene_split(root / world.name, "all", render_seed)
    val, train = seeded_split(split.train, 0.1, render_seed, "pretrain/val")
    return Scene("pretrain", train, val, split.test, {"layout": "kitti-object", "root": str(root)})


def disparity_range(name: str, maxdisp: int) -> int:
    """The disparity range of benchmark ``name``'s pairs: its own, else the network's ``maxdisp``
    (what a classical matcher is told to search, as a user sets it for a dataset)."""
    return get_benchmark(name).max_disparity or maxdisp


def load_benchmark(name: str, data_root: str | os.PathLike | None = None, preset: str = "cpu", seed: int = 0,
                   val_fraction: float = 0.1, progress: bool = True) -> TaskStream:
    """The task stream of benchmark ``name``: one :class:`Scene` per scene, in order.

    ``val`` is a deterministic ``val_fraction`` (at least one pair) of the dataset's training
    split, removed from ``train``.
    """
    spec = get_benchmark(name)
    if spec.synthetic is not None:
        data_root = ensure_synthetic(name, preset, seed, data_root, progress)
    elif spec.objects is not None:
        data_root = ensure_objects(name, preset, seed, data_root, progress)
    elif spec.prepare is not None and data_root is None:
        data_root = spec.prepare(cache_dir() / name)
    elif data_root is None:
        raise ValueError(f"benchmark {name!r} reads a real dataset: pass its --data-root")
    stream = []
    for ref in spec.scenes:
        extra = {"resize": ref.resize} if ref.resize else {}
        split = get_layout(ref.layout).scene_split(Path(data_root) / ref.subdir, ref.scene, seed, **extra)
        if ref.name != ref.scene:  # records carry the stream's scene name
            split.train[:] = [replace(r, scene=ref.name) for r in split.train]
            split.test[:] = [replace(r, scene=ref.name) for r in split.test]
        if len(split.train) > 1:
            val, train = seeded_split(split.train, val_fraction, seed, f"{ref.name}/val")
        else:
            train, val = split.train, []
        stream.append(Scene(ref.name, train, val, split.test, {"layout": ref.layout, "root": str(data_root)}))
    return stream


def order_stream(stream: TaskStream, order: str | None) -> TaskStream:
    """The scenes of ``stream`` in ``order``: comma-separated scene names or 0-based indices (each at
    most once; a subset is allowed), or ``reverse``; None or empty keeps the stream as it is."""
    if not order or not order.strip():
        return list(stream)
    if order.strip() == "reverse":
        return list(reversed(stream))
    names = [s.name for s in stream]
    picked = []
    for item in (part.strip() for part in order.split(",")):
        if item.isdigit() and item not in names:
            if int(item) >= len(stream):
                raise ValueError(f"--order: scene index {item} out of range; the stream has {len(stream)} scenes")
            picked.append(int(item))
        elif item in names:
            picked.append(names.index(item))
        else:
            raise ValueError(f"--order: unknown scene {item!r}; the stream's scenes: {', '.join(names)}")
    if len(set(picked)) != len(picked):
        raise ValueError(f"--order names a scene twice: {order!r}")
    return [stream[i] for i in picked]
