"""KITTI's object layout on a fake tree: labels read and written, three disjoint folds, calibration."""

import numpy as np
import pytest
from PIL import Image

from ragstereo.data.formats import FormatError
from ragstereo.data.layouts import kitti_object
from ragstereo.tasks.detection import Object3D

LINE = "Car 0.00 0 -1.58 587.01 173.33 614.12 200.12 1.65 1.67 3.64 -0.65 1.71 46.70 -1.59"
CALIB = "P0: " + " ".join(["1"] * 12) + "\nP2: 721.5 0 609.6 44.9 0 721.5 172.9 0.2 0 0 1 0.003\n"


def make_tree(root, n=10):
    base = root / "training"
    for i in range(n):
        name = f"{i:06d}"
        for side in ("image_2", "image_3"):
            (base / side).mkdir(parents=True, exist_ok=True)
            Image.fromarray(np.zeros((8, 12, 3), np.uint8)).save(base / side / f"{name}.png")
        for folder, text in (("label_2", LINE + "\nDontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 "
                                           "-1000 -1000 -10\n"), ("calib", CALIB)):
            (base / folder).mkdir(parents=True, exist_ok=True)
            (base / folder / f"{name}.txt").write_text(text)


def test_a_label_line_reads_into_its_fields_and_writes_back(tmp_path):
    make_tree(tmp_path, 3)
    car, dontcare = kitti_object.read_labels(tmp_path / "training" / "label_2" / "000000.txt")
    assert car == Object3D("Car", 0.0, 0, -1.58, (587.01, 173.33, 614.12, 200.12), (1.65, 1.67, 3.64),
                           (-0.65, 1.71, 46.70), -1.59)
    assert dontcare.cls == "DontCare" and car.height_2d == pytest.approx(26.79)
    detection = Object3D(**{**car.__dict__, "score": 0.8125})
    kitti_object.write_labels(tmp_path / "out" / "000000.txt", [car, detection])
    again = kitti_object.read_labels(tmp_path / "out" / "000000.txt")
    assert again == [car, detection]  # two decimals, as KITTI writes them; the score four


@pytest.mark.parametrize("text,message", [("Car 0 0 1 2 3", "6 fields"), ("Car " + "x " * 14, "not a number"),
                                          ("Car " + "nan " * 14, "not finite")])
def test_a_bad_label_line_is_refused_naming_the_file(tmp_path, text, message):
    (tmp_path / "bad.txt").write_text(text + "\n")
    with pytest.raises(FormatError, match=message):
        kitti_object.read_labels(tmp_path / "bad.txt")


def test_three_disjoint_folds_cover_every_frame_and_carry_labels_and_calibration(tmp_path):
    make_tree(tmp_path, 10)
    splits = [kitti_object.scene_split(tmp_path, scene, seed=0) for scene in kitti_object.SCENES]
    frames = [{r.left.name for r in s.train + s.test} for s in splits]
    assert sum(map(len, frames)) == 10 and len(set().union(*frames)) == 10
    record = splits[0].train[0]
    assert record.disparity is None and kitti_object.read_labels(record.meta["labels"])[0].cls == "Car"
    assert kitti_object.read_projection(record.meta["calib"])[0, 0] == pytest.approx(721.5)
    again = kitti_object.scene_split(tmp_path, "kitti-1", seed=0)
    assert [r.left for r in again.train] == [r.left for r in splits[0].train]


def test_a_missing_folder_or_too_few_frames_is_a_layout_error(tmp_path):
    from ragstereo.data.records import LayoutError

    with pytest.raises(LayoutError):
        kitti_object.scene_split(tmp_path, "kitti-1")
    make_tree(tmp_path, 2)
    with pytest.raises(LayoutError, match="at least 3 needed"):
        kitti_object.scene_split(tmp_path, "kitti-1")
    with pytest.raises(FormatError, match="no P3 line"):
        kitti_object.read_projection(tmp_path / "training" / "calib" / "000000.txt", "P3")


def test_a_crop_moves_the_projection_and_the_2d_boxes_with_its_window():
    import torch

    from ragstereo.data.transforms import random_crop
    from ragstereo.tasks.centres import project

    p2 = np.array([[721.5, 0, 609.6, 44.9], [0, 721.5, 172.9, 0.2], [0, 0, 1, 0.003]])
    obj = Object3D("Car", 0.0, 0, -1.58, (587.01, 173.33, 614.12, 200.12), (1.65, 1.67, 3.64), (-0.65, 1.71, 46.7), -1.59)
    rows, cols = torch.meshgrid(torch.arange(375.0), torch.arange(1242.0), indexing="ij")
    left = torch.stack([cols, rows, rows])  # each pixel holds its column and row: the window reads off the crop
    sample = {"left": left, "right": left.clone(), "objects": [obj], "projection": torch.from_numpy(p2)}
    crop = random_crop(sample, (200, 600), torch.Generator().manual_seed(3))
    assert crop["left"].shape == (3, 200, 600)
    x, y = int(crop["left"][0, 0, 0]), int(crop["left"][1, 0, 0])
    assert (x, y) != (0, 0)
    for point in (obj.location, (3.0, -1.0, 12.0)):
        u, v, depth = project(p2, point)
        u2, v2, depth2 = project(crop["projection"].numpy(), point)
        assert (u2, v2, depth2) == pytest.approx((u - x, v - y, depth))
    assert crop["objects"][0].bbox == pytest.approx((587.01 - x, 173.33 - y, 614.12 - x, 200.12 - y))
    assert crop["objects"][0].location == obj.location
    assert sample["projection"][0, 2] == 609.6  # the input is not changed
