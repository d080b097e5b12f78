"""The Python interface: load a model, predict a pair's disparity, ask the router.

    import ragstereo
    model = ragstereo.load_model("pretrained")          # or a run folder, or its model/
    disparity = model.predict(left, right)              # (H, W, 3) images, uint8 or floats in [0, 1]
    model.scenes, model.route(left)                     # a continual model's scenes, the router's choice
    boxes = model.detect(left, right, projection)       # a detector's (run --task detection) 3D boxes

``ragstereo predict`` is this plus reading and writing files; the options are the same.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from ragstereo.core.memory import keep_freed_memory
from ragstereo.inference.adaptation import polished_target, refined
from ragstereo.inference.model import ContinualModel, load_model as load_checkpointed, model_folder
from ragstereo.inference.tiling import (check_min_size, choose_scale, finite_answer, forward_in_strips,
                                         plan_strips, rescaled, scaled_size)
from ragstereo.inference.polish import PolishSettings, classical_answer, polish as polish_disparity, polish_settings
from ragstereo.inference.pretrained import shipped_base_model
from ragstereo.inference.sizing import Prediction, image_array, upscale_limit
from ragstereo.tasks.task import task_of
from ragstereo.train.precision import precision


class Model:
    """A loaded model (a single network or a continual model with its router) ready to answer pairs."""

    def __init__(self, network: ContinualModel, manifest: dict, device: torch.device):
        self.network, self.manifest, self.device = network, manifest, device
        self.last: Prediction | None = None

    @property
    def scenes(self) -> list[str]:
        """The scenes the model learned, in order (one path each)."""
        return list(self.network.scenes)

    @property
    def maxdisp(self) -> int:
        """The largest disparity the network answers at scale 1 (px)."""
        return int(self.network.config.maxdisp)

    def _tensor(self, image) -> torch.Tensor:
        array = image.detach().cpu().numpy() if isinstance(image, torch.Tensor) else image
        return torch.from_numpy(image_array(array))[None].to(self.device)

    def predict(self, left, right=None, *, scene: str | None = None, scale: float | None = None, refine: int = 0,
                refine_lr: float = 1e-3, bf16: bool = False, strip_rows: int | None = None,
                max_pixels: int | None = None, polish: bool | PolishSettings = True) -> np.ndarray:
        """The disparity (H, W) in px of the pair (a depth model: the left view's depth in metres; ``right``
        may then be None). ``scene`` forces that scene's path (default: the router's choice); ``scale`` runs
        the network on the pair resized (answers up to ``maxdisp / scale`` px; default: chosen from a coarse
        pass, :func:`~ragstereo.inference.tiling.choose_scale`; a depth model runs at 1); ``refine`` adapts a copy of
        the weights to the pair for that many steps first, with no ground truth: towards its own polished
        answer where SGBM agrees with it (:func:`~ragstereo.inference.adaptation.polished_target`), that answer
        then competing with the refined network's in the polish, or without the polish by the photometric loss;
        ``strip_rows`` runs horizontal
        strips (default: whole where the memory holds it); ``max_pixels`` refuses larger pairs; ``polish``
        refines a disparity at the pair's own size, SGBM's answer competing, by local census matching around it
        (:mod:`~ragstereo.inference.polish`; True: its default settings, False: the network's answer as it is)."""
        import time

        task = task_of(self.network.config)
        if right is None and task.views == 2:
            raise ValueError("a stereo model needs both views (only a depth model reads the left alone)")
        if refine and not task.photometric:
            raise ValueError(f"--refine adapts with the photometric loss of a stereo pair; a {task.name} model has none")
        pair = self._tensor(left), self._tensor(left if right is None else right)
        if pair[0].shape != pair[1].shape:
            raise ValueError(f"left {tuple(pair[0].shape[2:])} and right {tuple(pair[1].shape[2:])} differ in size")
        check_min_size(*pair[0].shape[2:])
        if scale is not None and not 0 < scale <= 16:
            raise ValueError(f"the scale must be above 0 and at most 16, got {scale}")
        self.network.select(scene)
        settings = polish_settings(polish) if task.output == "disparity" else None
        chosen, estimate = scale is None, None
        if chosen:
            scale = 1.0
            if task.scales_with_width:  # a depth model runs at 1
                with precision(self.device, bf16):
                    scale, estimate = choose_scale(self.network, *pair, self.maxdisp, upscale_limit(settings is not None))
        height, width = scaled_size(*pair[0].shape[2:], scale)  # what the network runs on
        rows = plan_strips(self.network.config, height, width, max_pixels, strip_rows)
        if rows is not None and refine:
            raise ValueError(f"--refine adapts on the whole pair at once, and this one runs in strips of {rows} rows "
                             "to fit the memory; shrink it with --scale (or leave --refine out)")
        run = self.network if rows is None else (lambda l, r: forward_in_strips(self.network, l, r, rows))
        views = [x[0].cpu().numpy().transpose(1, 2, 0) for x in pair]

        def answer(predict, hint: str | None) -> np.ndarray:
            with torch.inference_mode(), precision(self.device, bf16):
                disp = rescaled(predict, scale, disparity=task.scales_with_width)(*pair)[0].float().cpu().numpy()
            return finite_answer(disp, hint)

        start = time.perf_counter()
        target, taught = None, ()
        if refine and settings is not None:  # the network adapts to its own polished answer where SGBM agrees
            first = answer(run, None)
            classical = classical_answer(*views, first)
            taught = (polish_disparity(*views, first, settings, classical),)
            target = polished_target(taught[0], classical, (height, width))
        disp = answer(refined(run, self.network, refine, refine_lr, progress=True, target=target),
                      "refine_lr" if refine else None)
        if settings is not None:  # what the refined network was taught competes with its answer
            disp = polish_disparity(*views, disp, settings, candidates=taught)
        self.last = Prediction((height, width), rows, time.perf_counter() - start, scale, estimate, chosen,
                               settings is not None)
        return np.clip(disp, 0.0, None)

    def detect(self, left, right, projection, *, scene: str | None = None, threshold: float = 0.3,
               top_k: int = 50, bf16: bool = False) -> list:
        """A detector's 3D boxes (:class:`~ragstereo.tasks.detection.Object3D`, scored) in the pair, decoded
        through the left camera's 3 x 4 ``projection`` (KITTI's P2): the centres whose score reaches
        ``threshold``, at most ``top_k``; ``scene`` forces a path as in :meth:`predict`."""
        import time

        from ragstereo.tasks.centres import channels, decode

        config = self.network.config
        if config.task != "detection":
            raise ValueError(f"a {config.task} model answers {task_of(config).output}, not boxes (run --task detection)")
        projection = np.asarray(projection, dtype=np.float64)
        if projection.shape != (3, 4):
            raise ValueError(f"a projection is 3 x 4 (KITTI's P2), got shape {projection.shape}")
        pair = self._tensor(left), self._tensor(right)
        if pair[0].shape != pair[1].shape:
            raise ValueError(f"left {tuple(pair[0].shape[2:])} and right {tuple(pair[1].shape[2:])} differ in size")
        check_min_size(*pair[0].shape[2:])
        self.network.select(scene)
        start = time.perf_counter()
        with torch.inference_mode(), precision(self.device, bf16):
            maps = self.network(*pair)[0].float().cpu()
        self.last = Prediction(tuple(pair[0].shape[2:]), None, time.perf_counter() - start, 1.0, None, False)
        return decode(maps[:channels(config.classes)], projection, 3, config.classes, top_k, threshold)

    def route(self, left) -> str:
        """The scene the router picks for the left view (a model without a router: its default path)."""
        if not self.network.routers:
            return self.scenes[-1]
        with torch.inference_mode():
            return self.scenes[int(self.network.route(self._tensor(left)).scene[0])]


def load_model(path: str | os.PathLike = "pretrained", device: str | torch.device = "cpu") -> Model:
    """A model from a folder (a run folder or its ``model/``), or ``"pretrained"``: the base network
    that ships with ragstereo. Sets ``malloc`` to keep freed tensors' memory (:mod:`ragstereo.core.memory`)."""
    keep_freed_memory()
    folder = shipped_base_model() if str(path) == "pretrained" else model_folder(path)
    device = torch.device(device)
    network, manifest = load_checkpointed(folder, device)
    return Model(network, manifest, device)


def stream(model: str | os.PathLike, frames: str | os.PathLike, out: str | os.PathLike, *,
           device: str | torch.device = "cpu", scene: str | None = None, router: str | None = None,
           window: int | None = None, fmt: str = "png", oracle: bool = False, skip_bad: bool = False,
           camera=None, edge_threshold: float = 1.0, adapt: str = "none", adapt_lr: float = 1e-4,
           save: str | os.PathLike | None = None, progress: bool = True) -> dict:
    """``ragstereo stream`` as a function: the model in ``model`` (a run folder or its ``model/``) over
    ``frames`` (a folder with left/ and right/, or a frame list), routed per frame (``scene`` forces
    one path, ``router`` picks a router, ``window`` its majority window), into ``out`` (disparity/,
    color/, frames.csv, summary.json; with a ``camera``, depth/ and points/). ``adapt`` mad or full
    adapts the model online on each frame's photometric loss; ``save`` then writes the adapted model.
    Returns the stream's summary (with ``adaptation`` when adapting). Sets ``malloc`` as :func:`load_model` does."""
    from ragstereo.inference.streaming import infer_stream, read_frames

    keep_freed_memory()
    source = model_folder(model)
    if save is not None and adapt == "none":
        raise ValueError("--save writes an adapted model: it needs --adapt mad or full")
    if save is not None and (Path(save) / "manifest.json").is_file():
        raise FileExistsError(f"{save} holds a model already; choose a new --save folder")
    device = torch.device(device)
    read = read_frames(frames)
    network, _ = load_checkpointed(source, device)
    if task_of(network.config).views != 2:
        raise ValueError(f"{model} is a {network.config.task} model; stream runs stereo models (predict reads one frame of a "
                         "depth model)")
    if scene:
        network.select(scene)
    if router:
        network.use_router(router)
    window = window if window is not None else (network.router().config.window if network.routers else 1)
    settings = {"model": str(source.resolve()), "scene": scene, "router": router}
    adapter = None
    if adapt != "none":
        from ragstereo.inference.adaptation import OnlineAdapter

        adapter = OnlineAdapter(network, adapt, adapt_lr)
        settings["adapt_lr"] = adapt_lr
    summary = infer_stream(network, read, out, device, window, fmt, progress=progress, oracle=oracle,
                           skip_bad=skip_bad, settings=settings, camera=camera, edge_threshold=edge_threshold,
                           adapter=adapter)
    if adapter is not None:
        summary["adaptation"] = {**adapter.summary(), "mode": adapt, "lr": adapt_lr, "steps": adapter.steps}
        if save is not None:
            from ragstereo.inference.adaptation import save_adapted

            save_adapted(source, network, save, {**adapter.summary(), "frames": str(frames)})
            summary["adaptation"]["saved"] = str(save)
    return summary
