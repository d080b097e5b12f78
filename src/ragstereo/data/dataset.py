"""``SceneDataset``: stereo records read from disk into sample dicts of tensors."""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from ragstereo.data import formats
from ragstereo.data.records import StereoRecord
from ragstereo.data.transforms import resize_sample


def load_record(record: StereoRecord, with_labels: bool = True) -> dict:
    """Read one record: ``left``/``right`` (3, H, W) float32, ``disparity`` (H, W), ``valid`` (H, W),
    and where the record has one ``depth`` (H, W, metres) with ``depth_valid``; a record of the KITTI
    object layout (meta ``labels`` and ``calib``) adds ``objects`` (its KITTI labels) and
    ``projection`` (3, 4: the left camera's P2).

    Ground truth is read only when ``with_labels`` and the record has it; unlabelled samples
    carry no ``disparity``/``valid`` keys at all, so nothing can train on them by mistake.
    Record meta ``resize`` resizes the sample; ``colour_target`` (L*a*b* ``mean``/``std``)
    transfers the pair's colours (:mod:`ragstereo.data.colour`).
    """
    left = formats.read_image(record.left)
    right = formats.read_image(record.right)
    if left.shape != right.shape:
        raise formats.FormatError(record.right, f"right image {right.shape[:2]} differs from left {left.shape[:2]}")
    sample = {"left": torch.from_numpy(np.ascontiguousarray(left.transpose(2, 0, 1))),
              "right": torch.from_numpy(np.ascontiguousarray(right.transpose(2, 0, 1))),
              "scene": record.scene, "name": record.left.name}
    if with_labels and record.disparity is not None:
        disp, valid = formats.read_disparity(record.disparity, record.disparity_format)
        if disp.shape != left.shape[:2]:
            raise formats.FormatError(record.disparity, f"disparity {disp.shape} differs from image {left.shape[:2]}")
        sample["disparity"] = torch.from_numpy(disp)
        sample["valid"] = torch.from_numpy(valid)
    if with_labels and record.depth is not None:
        depth, depth_valid = formats.read_disparity(record.depth, "kitti")  # KITTI depth: the same uint16 code
        if depth.shape != left.shape[:2]:
            raise formats.FormatError(record.depth, f"depth {depth.shape} differs from image {left.shape[:2]}")
        sample["depth"] = torch.from_numpy(depth)
        sample["depth_valid"] = torch.from_numpy(depth_valid)
    if with_labels and "labels" in record.meta:
        from ragstereo.data.layouts.kitti_object import read_labels, read_projection

        sample["objects"] = read_labels(record.meta["labels"])
        sample["projection"] = torch.from_numpy(read_projection(record.meta["calib"]))
    if "resize" in record.meta:
        sample = resize_sample(sample, tuple(record.meta["resize"]))
    if "colour_target" in record.meta:  # a proxy pair dressed in a target scene's colours
        from ragstereo.data.colour import ColourStats, transfer_pair

        target = ColourStats(*(torch.tensor(record.meta["colour_target"][k]) for k in ("mean", "std")))
        left_t, right_t = transfer_pair(sample["left"][None], sample["right"][None], target)
        sample["left"], sample["right"] = left_t[0], right_t[0]
    return sample


class SceneDataset(Dataset):
    """Records of one scene (or several), with an optional transform applied per sample.

    ``transform(sample, generator)`` receives a per-item ``torch.Generator`` seeded from
    ``seed``, the epoch and the index, so augmentation is reproducible and independent of the
    order or the process in which items are read.
    """

    def __init__(self, records: Sequence[StereoRecord], transform: Callable | None = None,
                 with_labels: bool = True, seed: int = 0):
        self.records = list(records)
        self.transform = transform
        self.with_labels = with_labels
        self.seed = seed
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, index: int) -> dict:
        sample = load_record(self.records[index], self.with_labels)
        if self.transform is not None:
            gen = torch.Generator().manual_seed(hash((self.seed, self.epoch, index)) & 0x7FFFFFFF)
            sample = self.transform(sample, gen)
        return sample
