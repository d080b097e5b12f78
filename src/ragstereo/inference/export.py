"""ONNX export of a saved model: one static graph per scene path, plus a manifest.

Each path of a :class:`ContinualModel` (its genotype and units are fixed once learned) becomes a
plain network ``(left, right) -> disparity`` with inputs (1, 3, H, W) in [0, 1] and output
(1, H, W). Height and width are dynamic, in multiples of the network's stride (12 for the
default paths): the caller pads (replicate, bottom and right) and crops, as ``predict`` does.
``manifest.json`` says which file serves which scene and the stride; a routed model's router is
exported too (``router.onnx``: left image of the traced size -> reconstruction error and calibrated
z per scene) with the rule that picks the path.

Needs the optional extra ``ragstereo[onnx]`` (onnx, onnxscript; onnxruntime to check the graphs).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch

from ragstereo.core.files import atomic_path, checked_name
from ragstereo.inference.model import ContinualModel
from ragstereo.nn.network import inference_bytes
from ragstereo.tasks.task import task_of


class PathGraph(torch.nn.Module):
    """One path of a model as a two-input network (what the exporter traces)."""

    def __init__(self, model: ContinualModel, path: int):
        super().__init__()
        self.model, self.path = model, path

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return self.model.forward_scene(self.path, left, right)


def _require_exporter() -> None:
    try:
        import onnx  # noqa: F401
        import onnxscript  # noqa: F401
    except ImportError as exc:
        raise RuntimeError(f"ONNX export needs the extra: pip install 'ragstereo[onnx]' ({exc.name} is missing)") from None


def export_path(model: ContinualModel, path: int, file: str | os.PathLike, size: tuple[int, int]) -> Path:
    """Write path ``path`` of ``model`` as an ONNX graph traced at ``size`` (multiples of the stride)."""
    _require_exporter()
    stride = model.config.stride
    if size[0] % stride or size[1] % stride:
        raise ValueError(f"the trace size must be a multiple of the stride {stride}, got {size[0]} x {size[1]}")
    h = stride * torch.export.Dim("h_blocks", min=2, max=512)
    w = stride * torch.export.Dim("w_blocks", min=2, max=1024)
    # two distinct tensors: traced with one tensor as both inputs, the exporter computed the right
    # view's features from the left image (a graph that agreed on fresh networks, not on trained ones)
    left, right = torch.rand(2, 1, 3, *size)
    graph = PathGraph(model.eval(), path)
    with torch.no_grad():
        program = torch.onnx.export(graph, (left, right), input_names=["left", "right"],
                                    output_names=[task_of(model.config).output], dynamo=True,
                                    dynamic_shapes=({2: h, 3: w}, {2: h, 3: w}),
                                    verbose=False)
    file = Path(file)
    with atomic_path(file) as tmp:
        program.save(str(tmp))
    return file


class RouterGraph(torch.nn.Module):
    """A model's router as a one-input network: left image -> (reconstruction error per scene, calibrated z)."""

    def __init__(self, model: ContinualModel, router: str | None = None):
        super().__init__()
        self.model, self.router = model, router

    def forward(self, left: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        route = self.model.route(left, self.router)
        return route.errors, route.z


def export_router(model: ContinualModel, file: str | os.PathLike, size: tuple[int, int],
                  router: str | None = None) -> Path:
    """Write ``model``'s router (default: its default router) as an ONNX graph for left images of ``size``
    (fixed: the router resizes its input by its scale, which the exporter cannot keep symbolic)."""
    _require_exporter()
    graph = RouterGraph(model.eval(), router).eval()
    with torch.no_grad():
        program = torch.onnx.export(graph, (torch.rand(1, 3, *size),), input_names=["left"],
                                    output_names=["errors", "z"], dynamo=True, verbose=False)
    file = Path(file)
    with atomic_path(file) as tmp:
        program.save(str(tmp))
    return file


def export_model(model: ContinualModel, out: str | os.PathLike, scenes: list[str] | None = None,
                 size: tuple[int, int] = (48, 96), weights: str | None = None) -> dict:
    """Export the paths of ``scenes`` (default: the path the model runs when no scene is given, or
    every scene's when it routes) into ``out``; returns the manifest written beside them. ``weights``
    (the model manifest's weights file, named by its digest) is recorded: ``predict`` runs an export
    inside the model folder on onnxruntime only while it names the model's current weights."""
    out = Path(out)
    names = model.paths
    if scenes is None:
        scenes = names if model.routed else [names[model.selected]]
    unknown = [s for s in scenes if s not in names]
    if unknown:
        raise ValueError(f"the model has the paths {names}, not {unknown}")
    for scene in scenes:
        checked_name(scene)  # a scene of a model from elsewhere becomes a file name here
    if (out / "manifest.json").is_file() and json.loads((out / "manifest.json").read_text() or "{}").get(
            "format") != "ragstereo-onnx":
        raise ValueError(f"{out} holds a manifest.json that is not an ONNX export's (a model folder?); "
                         "choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    for scene in scenes:
        file = f"path-{scene}.onnx"
        export_path(model, names.index(scene), out / file, size)
        files[scene] = file
    task = task_of(model.config)
    manifest = {"format": "ragstereo-onnx", "version": 1, "paths": files, "stride": model.config.stride,
                "maxdisp": model.config.maxdisp,
                "inputs": "left, right: float32 (1, 3, H, W) in [0, 1]; H, W multiples of the stride "
                          "(pad bottom and right by replication, crop the output)",
                "output": f"{task.output}: float32 (1, H, W) in {'metres' if task.unit == 'm' else 'pixels'}"
                          + ("" if task.views == 2 else " (the right input is not read)"),
                "routing": "one path", "weights": weights}
    if task.name == "stereo":  # a stereo forward's memory is linear in the padded pixels (predict's check)
        stride = model.config.stride
        manifest["bytes_per_pixel"] = inference_bytes(model.config, stride, stride) / stride ** 2
    if model.routed and set(scenes) == set(names):  # every path is there for the router to pick from
        export_router(model, out / "router.onnx", size)
        calibration = model.router().calibration
        manifest["routing"] = {
            "file": "router.onnx", "router": model.default_router, "scenes": model.scenes,
            "input": f"left: float32 (1, 3, {size[0]}, {size[1]}) in [0, 1] (this size only)", "size": list(size),
            "outputs": "errors: float32 (1, scenes), each scene autoencoder's reconstruction error; z: the errors "
                       "calibrated on each scene's held-out frames",
            "rule": f"run the path of the scene with the smallest error; a frame whose z there exceeds "
                    f"{model.router().config.unknown_z} is unlike every known scene",
            "calibration": [list(c) for c in calibration]}
    with atomic_path(out / "manifest.json") as tmp:
        tmp.write_text(json.dumps(manifest, indent=2))
    return manifest


def shifted_pair(size: tuple[int, int], disparity: int,
                 generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """A textured left image (1, 3, H, W) and its right view, where the left pixel x is the right pixel
    x - ``disparity`` (a constant disparity, as a right camera sees it): a pair whose answer depends on
    both images (uniform noise on both sides hardly does)."""
    h, w = size
    coarse = torch.rand(1, 3, h // 4 + 1, w // 4 + 1, generator=generator)
    texture = torch.nn.functional.interpolate(coarse, size=(h, w + disparity), mode="bilinear", align_corners=False)
    texture = (0.7 * texture + 0.3 * torch.rand(1, 3, h, w + disparity, generator=generator)).clamp(0, 1)
    return texture[..., :w].contiguous(), texture[..., disparity:].contiguous()


def check_export(model: ContinualModel, out: str | os.PathLike, sizes: list[tuple[int, int]],
                 providers: tuple[str, ...] = ("CPUExecutionProvider",)) -> dict[str, float]:
    """Largest |onnxruntime - PyTorch| disparity difference per exported path over pairs of ``sizes``:
    uniform noise on both images, and a textured pair whose right view is the left one shifted
    (``providers``: onnxruntime's execution providers, in order of preference)."""
    try:
        import onnxruntime as ort
    except ImportError:
        raise RuntimeError("checking the export needs onnxruntime: pip install 'ragstereo[onnx]'") from None
    out = Path(out)
    manifest = json.loads((out / "manifest.json").read_text())
    generator = torch.Generator().manual_seed(0)
    worst = {}
    for scene, file in manifest["paths"].items():
        session = ort.InferenceSession(str(out / file), providers=list(providers))
        k = model.paths.index(scene)
        diffs = []
        for h, w in sizes:
            noise = tuple(torch.rand(2, 1, 3, h, w, generator=generator))
            for left, right in (noise, shifted_pair((h, w), max(1, model.config.maxdisp // 3), generator)):
                got = session.run(None, {"left": left.numpy(), "right": right.numpy()})[0]
                with torch.no_grad():
                    want = model.forward_scene(k, left, right).numpy()
                diffs.append(float(abs(got - want).max()))
        worst[scene] = max(diffs)
    routing = manifest.get("routing")
    if isinstance(routing, dict):  # the router: its reconstruction errors, relative to the largest
        session = ort.InferenceSession(str(out / routing["file"]), providers=list(providers))
        left = torch.rand(1, 3, *routing["size"], generator=generator)
        got = session.run(None, {"left": left.numpy()})[0]
        with torch.no_grad():
            want = model.route(left).errors.numpy()
        worst["router"] = float(abs(got - want).max() / max(abs(want).max(), 1e-12))
    return worst
