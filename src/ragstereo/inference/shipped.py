"""Where the shipped pretrained weights lie, found without importing PyTorch (``predict`` on
onnxruntime starts without it)."""

from __future__ import annotations

from pathlib import Path

from ragstereo.core.checkpoint import CheckpointError

PRETRAINED = Path(__file__).resolve().parents[1] / "pretrained"  # shipped ``ragstereo pretrain`` folders, one per preset


def shipped_base_model() -> Path:
    """The shipped base network's model folder (what ``predict`` runs without ``--model``)."""
    folders = sorted(PRETRAINED.glob("*/base/model/manifest.json")) if PRETRAINED.is_dir() else []
    if not folders:
        raise CheckpointError("no pretrained model ships with this installation; pass --model")
    return folders[0].parent
