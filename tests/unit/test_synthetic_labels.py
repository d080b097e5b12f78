"""KITTI labels of a rendered world: exact 3D boxes, 2D boxes, truncation and occlusion from the render."""

import math

import numpy as np
import pytest

from ragstereo.data.synthetic.labels import HEADING, object_labels
from ragstereo.data.synthetic.render import Box, Camera, World, render_view
from ragstereo.data.synthetic.textures import Material
from ragstereo.tasks.detection import bev_corners

CAM = Camera(height=60, width=120, focal=60.0, baseline=0.5)
GREY = Material((0.5, 0.5, 0.5), noise_amp=0.0)


def car(x0, x1, z0, z1, height=1.5, kind="Car"):
    return Box((x0, 1.65 - height, z0), (x1, 1.65, z1), GREY, kind)


def labels_of(*boxes, origin_x=0.0):
    world = World(ground=[(-1e9, 1e9, GREY)], boxes=list(boxes))
    return object_labels(world, render_view(world, CAM, origin_x), CAM, origin_x)


def test_a_car_in_full_view_gets_its_exact_box():
    (label,) = labels_of(car(-1.0, 1.0, 10.0, 14.0))
    assert label.cls == "Car" and label.occluded == 0 and label.truncated == 0.0
    assert label.dimensions == pytest.approx((1.5, 2.0, 4.0)) and label.location == pytest.approx((0.0, 1.65, 12.0))
    assert label.rotation_y == HEADING and label.alpha == pytest.approx(HEADING)
    xs, zs = zip(*bev_corners(label))  # the label's footprint is the box's
    assert (min(xs), max(xs), min(zs), max(zs)) == pytest.approx((-1.0, 1.0, 10.0, 14.0))
    left, top, right, bottom = label.bbox  # the near face, 2 m wide at 10 m: 12 px, centred
    assert right - left == pytest.approx(12.0) and (left + right) / 2 == pytest.approx(CAM.cx)
    assert bottom == pytest.approx(CAM.focal * 1.65 / 10.0 + CAM.cy)


def test_scenery_is_not_labelled_and_a_car_out_of_sight_neither():
    assert labels_of(car(-1.0, 1.0, 10.0, 14.0, kind="")) == []
    assert labels_of(car(-1.0, 1.0, -14.0, -10.0)) == []  # behind the camera


def test_a_car_behind_another_is_occluded_and_one_at_the_edge_truncated():
    near, far = car(-1.0, 1.0, 8.0, 12.0), car(-0.5, 1.5, 20.0, 24.0)
    labels = {lab.location[2]: lab for lab in labels_of(near, far)}
    assert labels[10.0].occluded == 0 and labels[22.0].occluded == 2  # mostly hidden by the near car
    (edge,) = labels_of(car(9.0, 11.0, 10.0, 14.0))  # its near face projects to columns 113.5 to 125.5
    assert 0.2 < edge.truncated < 0.8 and edge.bbox[2] == CAM.width - 1


def test_the_camera_position_moves_the_labels_location():
    (label,) = labels_of(car(-1.0, 1.0, 10.0, 14.0), origin_x=0.5)
    assert label.location[0] == pytest.approx(-0.5)
    assert label.alpha == pytest.approx(math.remainder(HEADING - math.atan2(-0.5, 12.0), 2 * math.pi))


def test_a_world_of_the_benchmark_labels_its_cars_pedestrians_and_poles():
    from ragstereo.data.synthetic.worlds import build_world

    kinds = set()
    for seed in range(4):
        world = build_world("campus", np.random.default_rng(seed))
        kinds |= {b.kind for b in world.boxes}
        assert all(lab.cls in ("Car", "Pedestrian", "Pole") for lab in labels_of(*world.boxes))
    assert {"Car", "Pedestrian", "Pole"} <= kinds


def test_an_object_set_is_read_by_the_kitti_object_loader(tmp_path):
    from ragstereo.data.benchmarks import BENCHMARKS
    from ragstereo.data.layouts import kitti_object
    from ragstereo.data.synthetic import RenderSize
    from ragstereo.data.synthetic.objects import write_object_set

    spec = next(s for s in BENCHMARKS["synthetic-weather"].synthetic if s.name == "sunny")
    size = RenderSize(48, 96, 4, 2)
    write_object_set(tmp_path / "objects", spec, size, seed=0)
    splits = [kitti_object.scene_split(tmp_path / "objects", s) for s in kitti_object.SCENES]
    assert sum(len(s.train) + len(s.test) for s in splits) == 6
    record = splits[0].train[0]
    projection = kitti_object.read_projection(record.meta["calib"], "P3")
    assert projection[0, 0] == size.camera().focal
    assert projection[0, 3] == pytest.approx(-size.camera().focal * size.camera().baseline)
    from ragstereo.data.dataset import load_record

    sample = load_record(record)  # the left view's disparity (the detector's auxiliary target) comes along
    assert record.disparity is not None and sample["disparity"].shape == sample["left"].shape[1:]
    assert sample["valid"].any() and sample["projection"].shape == (3, 4)
    assert [o.cls for o in sample["objects"]] == [o.cls for o in kitti_object.read_labels(record.meta["labels"])]
    labels = [lab for s in splits for r in s.train + s.test for lab in kitti_object.read_labels(r.meta["labels"])]
    assert labels and {lab.cls for lab in labels} <= {"Car", "Pedestrian", "Pole"}
    with pytest.raises(FileExistsError, match="not empty"):
        write_object_set(tmp_path / "objects", spec, size)


def test_a_turned_box_renders_as_the_turned_solid():
    from dataclasses import replace

    from ragstereo.data.synthetic.render import _intersect_box, _intersect_turned, _ray_grid

    a, b = _ray_grid(CAM)
    straight = car(-1.0, 1.0, 10.0, 14.0)
    t_fast, axis_fast = _intersect_box(0.0, a, b, straight)
    t_slab, axis_slab = _intersect_turned(0.0, a, b, straight)  # the general slab test at heading 0
    assert np.allclose(np.where(np.isfinite(t_fast), t_fast, -1), np.where(np.isfinite(t_slab), t_slab, -1))
    assert (axis_fast[np.isfinite(t_fast)] == axis_slab[np.isfinite(t_fast)]).all()
    # turned a quarter about its centre (0, 12): the box 4 m wide and 2 m long, seen from the camera
    quarter = replace(straight, heading=math.pi / 2)
    wide = car(-2.0, 2.0, 11.0, 13.0)
    depth = lambda box: render_view(World(ground=[(-1e9, 1e9, GREY)], boxes=[box]), CAM, 0.0).depth
    assert np.allclose(depth(quarter), depth(wide), atol=1e-6)


def test_a_turned_car_is_labelled_with_its_heading_and_its_turned_footprint():
    from dataclasses import replace

    heading = 0.4
    box = replace(car(-1.0, 1.0, 10.0, 14.0), heading=heading)
    (label,) = labels_of(box)
    assert label.rotation_y == pytest.approx(HEADING + heading) and label.dimensions == pytest.approx((1.5, 2.0, 4.0))
    assert label.location == pytest.approx((0.0, 1.65, 12.0))
    footprint = sorted((round(x, 6), round(z, 6)) for x, z in bev_corners(label))
    corners = sorted({(round(x, 6), round(z, 6)) for x, _, z in box.corners()})
    assert footprint == corners  # KITTI's rotation of the label and the renderer's of the box agree


def test_turned_vehicles_change_the_cars_only_and_leave_the_default_rendering_alone():
    from ragstereo.data.synthetic import RENDER_SIZES, SceneSpec, render_stereo_pair

    spec, cam = SceneSpec("c", "cloudy", ("city",)), RENDER_SIZES["smoke"].camera()
    plain = render_stereo_pair(spec, cam, 0, 3, labels=True)
    again = render_stereo_pair(spec, cam, 0, 3, labels=True)
    turned = render_stereo_pair(spec, cam, 0, 3, labels=True, turn_vehicles=True)
    assert np.array_equal(plain["left"], again["left"])
    cars = [o for o in turned["objects"] if o.cls == "Car"]
    assert cars and any(abs(o.rotation_y - HEADING) > 1e-3 for o in cars)
    assert [o for o in turned["objects"] if o.cls != "Car"] == [o for o in plain["objects"] if o.cls != "Car"]


def test_the_object_benchmarks_render_their_sets_once_and_split_them_into_scenes(tmp_path):
    from ragstereo.data.benchmarks import load_benchmark

    folds = load_benchmark("synthetic-objects", data_root=tmp_path / "a", preset="smoke", progress=False)
    assert [s.name for s in folds] == ["kitti-1", "kitti-2", "kitti-3"]
    lefts = [{r.left for r in s.train + s.val + s.test} for s in folds]
    assert sum(map(len, lefts)) == len(set().union(*lefts)) == 3 * 12  # three disjoint folds of the preset's pairs
    stamp = (tmp_path / "a" / "objects" / "training" / "label_2").stat().st_mtime_ns
    load_benchmark("synthetic-objects", data_root=tmp_path / "a", preset="smoke", progress=False)
    assert (tmp_path / "a" / "objects" / "training" / "label_2").stat().st_mtime_ns == stamp  # not rendered again
    weather = load_benchmark("synthetic-objects-weather", data_root=tmp_path / "b", preset="smoke", progress=False)
    assert [s.name for s in weather] == ["cloudy", "foggy", "rainy", "sunny"]
    assert all(r.left.parts[-4] == s.name and r.scene == s.name for s in weather for r in s.train + s.test)
    (tmp_path / "c" / "objects").mkdir(parents=True)
    (tmp_path / "c" / "objects" / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="other than an object set"):
        load_benchmark("synthetic-objects", data_root=tmp_path / "c", preset="smoke", progress=False)
    assert (tmp_path / "c" / "objects" / "notes.txt").read_text() == "mine"


def test_the_object_sets_camera_has_twice_the_focal_length_and_the_same_largest_ground_disparity(tmp_path):
    from ragstereo.data.benchmarks import OBJECT_ZOOM, load_benchmark, synthetic_root
    from ragstereo.data.layouts import kitti_object
    from ragstereo.data.synthetic import RENDER_SIZES, render_stereo_pair

    record = load_benchmark("synthetic-objects", data_root=tmp_path, preset="smoke", progress=False)[0].train[0]
    size = RENDER_SIZES["smoke"]
    assert kitti_object.read_projection(record.meta["calib"])[0, 0] == pytest.approx(OBJECT_ZOOM * size.camera().focal)
    assert "zoom2" in synthetic_root("synthetic-objects", "smoke", 0).name  # never a render of the other lens
    assert "zoom" not in synthetic_root("synthetic-weather", "smoke", 0).name
    from ragstereo.data.benchmarks import BENCHMARKS

    spec = BENCHMARKS["synthetic-objects"].objects[0]
    wide, narrow = (render_stereo_pair(spec, size.camera(z), 0, 0, labels=True) for z in (1.0, OBJECT_ZOOM))
    # the nearest ground, at the bottom row, has disparity B (v - cy) / camera height whatever the focal length
    assert wide["disparity"][-1].max() == pytest.approx(narrow["disparity"][-1].max(), rel=0.05)
