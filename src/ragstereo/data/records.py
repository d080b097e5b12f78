"""Plain records of stereo data on disk, shared by every dataset layout."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ragstereo.core.files import write_text


class LayoutError(FileNotFoundError):
    """A data root does not match the layout expected for its dataset."""


@dataclass(frozen=True)
class StereoRecord:
    """One stereo pair: image paths, the disparity path (None when unlabelled) and its format."""

    left: Path
    right: Path
    disparity: Path | None
    scene: str
    disparity_format: str = "kitti"
    # Extra per-record facts a reader needs (camera focal and baseline for depth maps, ...).
    meta: dict = field(default_factory=dict, hash=False, compare=False)
    depth: Path | None = None  # metric depth of the left view (KITTI depth PNG: z = p / 256 m), where there is one

    def unlabelled(self) -> "StereoRecord":
        """The same pair without ground truth (self-supervised training)."""
        return StereoRecord(self.left, self.right, None, self.scene, self.disparity_format, self.meta)


@dataclass(frozen=True)
class SceneSplit:
    """The train and test records of one scene, as the dataset defines them."""

    name: str
    train: list[StereoRecord]
    test: list[StereoRecord]


def require_dir(path: Path, what: str) -> Path:
    if not path.is_dir():
        raise LayoutError(f"{what}: missing folder {path}")
    return path


def require_file(path: Path, what: str) -> Path:
    if not path.is_file():
        raise LayoutError(f"{what}: missing file {path}")
    return path


def seeded_split(items: Sequence, counts_or_fraction, seed: int, key: str) -> tuple[list, list]:
    """Deterministic train/test split of ``items`` (sorted first, so the order on disk is moot).

    ``counts_or_fraction`` is either a train fraction (float) or ``(n_train, n_test)``. The
    permutation depends only on ``seed`` and ``key`` (the scene's name), never on global state.
    """
    items = sorted(items, key=str)
    digest = sum((i + 1) * ord(c) for i, c in enumerate(key))
    order = np.random.default_rng([seed, digest]).permutation(len(items))
    shuffled = [items[i] for i in order]
    if isinstance(counts_or_fraction, float):
        n_train = int(round(counts_or_fraction * len(items)))
        n_train = min(max(n_train, 1), len(items) - 1) if len(items) > 1 else len(items)
        return sorted(shuffled[:n_train], key=str), sorted(shuffled[n_train:], key=str)
    n_train, n_test = counts_or_fraction
    if len(items) < n_train + n_test:
        # a smaller copy of the dataset: keep the proportions
        return seeded_split(items, n_train / (n_train + n_test), seed, key)
    return (sorted(shuffled[:n_train], key=str), sorted(shuffled[n_train:n_train + n_test], key=str))


def read_split_list(path: Path) -> list[str]:
    """Relative paths, one per line; blank lines and '#' comments are ignored."""
    lines = require_file(path, "split list").read_text().splitlines()
    return [ln.strip() for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]


def write_split_list(path: Path, rel_paths: Sequence[str]) -> None:
    write_text(path, "".join(f"{p}\n" for p in rel_paths))


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def list_images(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
