"""The pretrained weights every method starts from: a ``ragstereo pretrain`` folder, or the ones shipped."""

from __future__ import annotations

import os
from pathlib import Path

from ragstereo.core.checkpoint import CheckpointError, load_checkpoint
from ragstereo.inference import shipped
from ragstereo.inference.shipped import shipped_base_model  # noqa: F401 (re-exported)
from ragstereo.nn.cell import inherit_into_supernet
from ragstereo.nn.network import NetConfig, StereoNet, load_from


class Initialisation:
    """Pretrained weights every method starts from (``--init DIR``: a ``ragstereo pretrain`` folder).

    ``base``: the base network (the base genotype), for every network a baseline builds and for
    Learn to Grow's new units; ``supernet``: the weight-sharing supernet, where RAG's cell search
    starts (its new units then inherit from the searched supernet as always). ``describe()`` is
    what a run records, so a resume with another initialisation is refused.
    """

    def __init__(self, folder: str | os.PathLike, config: NetConfig, name: str | None = None):
        self.folder = Path(folder)
        self.name = name  # the shipped weights' name (``pretrained:cpu``), recorded instead of the folder
        self.steps: dict[str, int | None] = {}
        self.weights: dict[str, str | None] = {}  # each network's weights file (named by its content's digest)
        self.pool = False
        self.base = self._load("base", config, supernet=False)
        self.supernet = self._load("supernet", config, supernet=True) if (
            self.folder / "supernet" / "model" / "manifest.json").is_file() else None

    def _load(self, kind: str, config: NetConfig, supernet: bool) -> StereoNet:
        """The pretrained ``kind`` network; a detector (``config``) starts from a detector's pretraining
        whole (``ragstereo pretrain --task detection``), or from a stereo network's Feature and Matching
        Nets: the network loaded is then that one."""
        manifest, tensors = load_checkpoint(self.folder / kind / "model")
        saved = NetConfig.from_dict(manifest["model"]["config"])
        config = config if saved.task == "detection" else config.matcher
        changed = saved.differences(config)
        if changed:
            raise CheckpointError(f"{self.folder / kind}: pretrained for another network (its {', '.join(changed)} "
                                  f"differ: {saved}); this run's is {config}")
        net = StereoNet(config, supernet=supernet)
        net.load_state_dict(tensors)
        self.steps[kind] = manifest.get("pretrain", {}).get("steps_done")
        self.weights[kind] = manifest.get("weights")
        if supernet:  # a weight pool runs genotypes; an older supernet summed every edge of a node
            self.pool = manifest["model"].get("paths") == "genotype"
        return net

    def describe(self) -> dict:
        """The folder (or the shipped weights' name), the pretraining steps of the base network
        (``steps``) and of the supernet (``supernet_steps``, None without one), and the weights files
        (``weights``: their names hold a digest of their bytes, so a run made from another shipped base,
        of the same name and steps, is not taken for one of this base)."""
        return {"folder": self.name or str(self.folder.resolve()), "steps": self.steps["base"],
                "supernet": self.supernet is not None, "supernet_steps": self.steps.get("supernet"),
                "weights": {kind: self.weights.get(kind) for kind in ("base", "supernet")}}

    def search_start(self) -> StereoNet:
        """The weight pool a cell search starts from: the pretrained supernet, or where the pretraining
        trained none (``--no-supernet``, as the shipped detector's) :meth:`pool_from_base`."""
        return self.supernet if self.supernet is not None else self.pool_from_base()

    def pool_from_base(self) -> StereoNet:
        """A weight pool built from the base network: every op of the base genotype on its edge, and the
        stems and head, from there; the other ops fresh."""
        supernet = StereoNet(self.base.config, supernet=True)
        for name, unit in supernet.units.items():
            inherit_into_supernet(unit, self.base.units[name])
        return supernet

    def base_weights(self, net: StereoNet) -> StereoNet:
        """``net`` (a base-genotype network) with the pretrained base weights (a detector's head too where the
        pretraining was a detector's; from a stereo pretraining it keeps its own)."""
        load_from(net, self.base)
        return net


def shipped_pretrained(config: NetConfig) -> Path | None:
    """The shipped pretraining folder (``shipped.PRETRAINED/<name>``) whose networks are ``config``'s, or None.
    A detector starts from a shipped detector's pretraining (``cpu-detection``) where one ships, else from
    the shipped stereo network's (its head then starts fresh)."""
    saved = {folder: NetConfig.from_dict(network) for folder, network in shipped.shipped_networks().items()}
    for wanted in dict.fromkeys((config, config.matcher)):
        for folder, network in saved.items():
            if network == wanted:
                return folder
    return None


def resolve_initialisation(spec: str | os.PathLike, config: NetConfig) -> Initialisation | None:
    """What ``--init`` names: ``scratch`` (None), ``pretrained`` (the shipped weights for ``config``'s
    network, or None where none ship: the ``smoke`` and ``paper`` networks), ``pretrained:NAME`` (the
    shipped folder NAME, as a run records it) or a ``ragstereo pretrain`` folder."""
    spec = str(spec)
    if spec == "scratch":
        return None
    if spec == "pretrained":
        folder = shipped_pretrained(config)
        return None if folder is None else Initialisation(folder, config, name=f"pretrained:{folder.name}")
    if spec.startswith("pretrained:"):
        folder = shipped.PRETRAINED / spec.split(":", 1)[1]
        if not (folder / "base" / "model" / "manifest.json").is_file():
            raise CheckpointError(f"no shipped pretrained weights named {folder.name!r}")
        return Initialisation(folder, config, name=spec)
    return Initialisation(spec, config)
