"""Where the shipped pretrained weights lie, found without importing PyTorch (``predict`` on
onnxruntime starts without it)."""

from __future__ import annotations

import json
from pathlib import Path

from ragstereo.core.checkpoint import CheckpointError

PRETRAINED = Path(__file__).resolve().parents[1] / "pretrained"  # shipped ``ragstereo pretrain`` folders, one per preset


def shipped_base_model() -> Path:
    """The shipped base network's model folder (what ``predict`` runs without ``--model``): a disparity
    network's, never a shipped detector's (``cpu-detection``)."""
    folders = sorted(PRETRAINED.glob("*/base/model/manifest.json")) if PRETRAINED.is_dir() else []
    for manifest in folders:
        try:
            task = json.loads(manifest.read_text())["model"]["config"].get("task", "stereo")
        except (ValueError, KeyError, TypeError, AttributeError):
            continue
        if task == "stereo":
            return manifest.parent
    raise CheckpointError("no pretrained model ships with this installation; pass --model")
