"""Where the shipped pretrained weights lie, found without importing PyTorch (``predict`` on
onnxruntime starts without it)."""

from __future__ import annotations

from pathlib import Path

from ragstereo.core.checkpoint import CheckpointError, read_manifest

PRETRAINED = Path(__file__).resolve().parents[1] / "pretrained"  # shipped ``ragstereo pretrain`` folders, one per preset


def shipped_networks() -> dict[Path, dict]:
    """Each shipped pretraining folder (sorted by name) and the config its base network records (plain JSON
    data); folders without a readable base manifest are left out."""
    networks = {}
    for manifest in sorted(PRETRAINED.glob("*/base/model/manifest.json")) if PRETRAINED.is_dir() else []:
        try:
            spec = read_manifest(manifest.parent).get("model")
        except CheckpointError:
            continue
        config = spec.get("config") if isinstance(spec, dict) else None
        if isinstance(config, dict):
            networks[manifest.parents[2]] = config
    return networks


def shipped_base_model() -> Path:
    """The shipped base network's model folder (what ``predict`` runs without ``--model``): a disparity
    network's, never a shipped detector's (``cpu-detection``)."""
    for folder, config in shipped_networks().items():
        if config.get("task", "stereo") == "stereo":
            return folder / "base" / "model"
    raise CheckpointError("no pretrained model ships with this installation; pass --model")
