"""Each dataset layout on a fake tree in tmp_path, files in the real formats."""

import numpy as np
import pytest
from PIL import Image

from ragstereo.data import formats
from ragstereo.data.dataset import load_record
from ragstereo.data.layouts import LAYOUTS, get_layout
from ragstereo.data.records import LayoutError

H, W = 8, 12


def _img(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((H, W, 3), 128, np.uint8)).save(path)


def _disp(path, value=4.0):
    formats.write_kitti_disparity(path, np.full((H, W), value))


def make_drivingstereo(root, n=5, scenes=("cloudy", "foggy", "rainy", "sunny")):
    for s in scenes:
        for i in range(n):
            _img(root / s / "left-image-half-size" / f"f{i}.jpg")
            _img(root / s / "right-image-half-size" / f"f{i}.jpg")
            _disp(root / s / "disparity-map-half-size" / f"f{i}.png")


def make_kitti_raw(root):
    for scene in ("residential", "city", "road", "campus"):
        for drive, n in (("2011_09_26_drive_0001_sync", 4), ("2011_09_26_drive_0002_sync", 2)):
            for i in range(n):
                base = root / scene / drive
                _img(base / "image_02" / "data" / f"{i:010d}.png")
                _img(base / "image_03" / "data" / f"{i:010d}.png")
                _disp(base / "proj_disp" / f"{i:010d}.png")


def make_kitti_stereo(root):
    for year, (l, r, d) in {"kitti2012": ("colored_0", "colored_1", "disp_occ"),
                            "kitti2015": ("image_2", "image_3", "disp_occ_0")}.items():
        for i in range(5):
            base = root / year / "training"
            _img(base / l / f"{i:06d}_10.png")
            _img(base / r / f"{i:06d}_10.png")
            _disp(base / d / f"{i:06d}_10.png")


def make_vkitti2(root):
    for scene in ("01", "02", "06", "18", "20"):
        for variant in ("15-deg-left", "15-deg-right", "30-deg-left", "30-deg-right"):
            frames = root / f"Scene{scene}" / variant / "frames"
            for i in range(2):
                _img(frames / "rgb" / "Camera_0" / f"rgb_{i:05d}.jpg")
                _img(frames / "rgb" / "Camera_1" / f"rgb_{i:05d}.jpg")
                p = frames / "depth" / "Camera_0" / f"depth_{i:05d}.png"
                p.parent.mkdir(parents=True, exist_ok=True)
                Image.fromarray(np.full((H, W), 2000, np.uint16)).save(p)


def make_sceneflow(root):
    for subset, rel in (("flyingthings3d", "TRAIN/A/0000"), ("monkaa", "a_rain_of_stones_x2"),
                        ("driving", "15mm_focallength/scene_forwards/fast")):
        for split_rel in ([rel, rel.replace("TRAIN", "TEST")] if "TRAIN" in rel else [rel]):
            for i in range(4):
                for side in ("left", "right"):
                    _img(root / subset / "frames_cleanpass" / split_rel / side / f"{i:04d}.png")
                formats.write_pfm(root / subset / "disparity" / split_rel / "left" / f"{i:04d}.pfm",
                                  np.full((H, W), 3.0, np.float32))


def make_cityscapes(root):
    for city in ("bremen", "dusseldorf", "hamburg", "strasbourg"):
        for i in range(5):
            stem = f"{city}_000000_{i:06d}"
            _img(root / "leftImg8bit" / "train" / city / f"{stem}_leftImg8bit.png")
            _img(root / "rightImg8bit" / "train" / city / f"{stem}_rightImg8bit.png")
            p = root / "disparity" / "train" / city / f"{stem}_disparity.png"
            p.parent.mkdir(parents=True, exist_ok=True)
            arr = np.full((H, W), 1 + 256 * 6, np.uint16)
            arr[:, :3] = 0  # invalid strip
            Image.fromarray(arr).save(p)


def make_middlebury(root):
    _img(root / "motorcycle" / "im0.png")
    _img(root / "motorcycle" / "im1.png")
    disp = np.full((H, W), 5.0, np.float32)
    disp[0] = np.inf  # unknown
    formats.write_pfm(root / "motorcycle" / "disp0.pfm", disp)
    (root / "motorcycle" / "calib.txt").write_text("cam0=[100 0 6; 0 100 4; 0 0 1]\ndoffs=2\nbaseline=150\n")


def make_kitti_object(root, n=9):
    base = root / "training"
    calib = "".join(f"{k}: 100 0 6 0 0 100 4 0 0 0 1 0\n" for k in ("P0", "P1", "P2", "P3"))
    for i in range(n):
        _img(base / "image_2" / f"{i:06d}.png")
        _img(base / "image_3" / f"{i:06d}.png")
        _disp(base / "disp_2" / f"{i:06d}.png")  # the optional disparity of the procedural sets
        for folder, text in (("label_2", "Car 0.00 0 0.0 2 2 6 6 1.5 1.6 4.0 0.0 1.6 20.0 0.0\n"), ("calib", calib)):
            (base / folder).mkdir(parents=True, exist_ok=True)
            (base / folder / f"{i:06d}.txt").write_text(text)


MAKERS = {"drivingstereo": make_drivingstereo, "kitti-raw": make_kitti_raw, "kitti-stereo": make_kitti_stereo,
          "vkitti2": make_vkitti2, "sceneflow": make_sceneflow, "cityscapes": make_cityscapes,
          "middlebury": make_middlebury, "kitti-object": make_kitti_object}
TEST_ONLY = {"middlebury"}  # one evaluation pair per scene


def test_every_layout_has_a_fake_tree():
    assert set(MAKERS) == set(LAYOUTS)


@pytest.mark.parametrize("name", sorted(MAKERS))
def test_layout_reads_fake_tree(tmp_path, name):
    MAKERS[name](tmp_path)
    layout = get_layout(name)
    for scene in layout.SCENES:
        split = layout.scene_split(tmp_path, scene, seed=0)
        assert split.test and (bool(split.train) != (name in TEST_ONLY))
        assert not {r.left for r in split.train} & {r.left for r in split.test}
        sample = load_record((split.train or split.test)[0])
        assert sample["left"].shape[0] == 3 and sample["disparity"].shape == sample["left"].shape[1:]
        assert sample["valid"].any()


@pytest.mark.parametrize("name", sorted(MAKERS))
def test_split_is_deterministic(tmp_path, name):
    MAKERS[name](tmp_path)
    layout = get_layout(name)
    scene = layout.SCENES[0]
    a, b = layout.scene_split(tmp_path, scene, 0), layout.scene_split(tmp_path, scene, 0)
    assert [r.left for r in a.train] == [r.left for r in b.train]
    assert [r.left for r in a.test] == [r.left for r in b.test]


@pytest.mark.parametrize("name", sorted(MAKERS))
def test_empty_root_names_the_missing_folder(tmp_path, name):
    layout = get_layout(name)
    with pytest.raises(LayoutError, match="missing"):
        layout.scene_split(tmp_path, layout.SCENES[0], 0)


def test_missing_right_image_is_named(tmp_path):
    make_drivingstereo(tmp_path, scenes=("sunny",))
    victim = tmp_path / "sunny" / "right-image-half-size" / "f2.jpg"
    victim.unlink()
    with pytest.raises(LayoutError, match="f2.jpg"):
        get_layout("drivingstereo").scene_split(tmp_path, "sunny", 0)


def test_drivingstereo_split_lists_are_used(tmp_path):
    make_drivingstereo(tmp_path, scenes=("rainy",))
    (tmp_path / "splits").mkdir()
    (tmp_path / "splits" / "rainy_train.txt").write_text("rainy/left-image-half-size/f0.jpg\n# note\n")
    (tmp_path / "splits" / "rainy_test.txt").write_text("rainy/left-image-half-size/f4.jpg\n")
    split = get_layout("drivingstereo").scene_split(tmp_path, "rainy", 0)
    assert [r.left.name for r in split.train] == ["f0.jpg"]
    assert [r.left.name for r in split.test] == ["f4.jpg"]


def test_kitti_raw_tests_on_its_own_drive(tmp_path):
    make_kitti_raw(tmp_path)
    split = get_layout("kitti-raw").scene_split(tmp_path, "city", 0)
    assert {r.left.parts[-4] for r in split.test} == {"2011_09_26_drive_0002_sync"}
    assert {r.left.parts[-4] for r in split.train} == {"2011_09_26_drive_0001_sync"}


def test_flyingthings_uses_its_own_test_folder(tmp_path):
    make_sceneflow(tmp_path)
    split = get_layout("sceneflow").scene_split(tmp_path, "flyingthings3d", 0)
    assert all("TEST" in r.left.parts for r in split.test)
    assert all("TRAIN" in r.left.parts for r in split.train)


def test_cityscapes_resize_keeps_invalid_pixels_invalid(tmp_path):
    make_cityscapes(tmp_path)
    split = get_layout("cityscapes").scene_split(tmp_path, "bremen", 0)
    sample = load_record(split.train[0])
    assert sample["left"].shape[1:] == (384, 1248)
    d, valid = sample["disparity"], sample["valid"]
    # the source is 6 px everywhere valid, at width 12; scaled by 1248 / 12 with no zeros blended in
    assert valid.any() and (~valid).any()
    assert float(d[valid].min()) == pytest.approx(6.0 * 1248 / 12)
    assert float(d[valid].max()) == pytest.approx(6.0 * 1248 / 12)


def test_unknown_scene_and_layout():
    with pytest.raises(ValueError, match="unknown DrivingStereo scene"):
        get_layout("drivingstereo").scene_split(".", "snowy", 0)
    with pytest.raises(ValueError, match="unknown dataset layout"):
        get_layout("no-such-layout")


def test_order_stream_by_names_indices_reverse_and_refusals():
    from types import SimpleNamespace

    from ragstereo.data.benchmarks import order_stream

    stream = [SimpleNamespace(name=n) for n in ("cloudy", "foggy", "rainy", "sunny")]
    names = lambda s: [x.name for x in s]
    assert names(order_stream(stream, None)) == names(stream) == names(order_stream(stream, " "))
    assert names(order_stream(stream, "sunny, cloudy")) == ["sunny", "cloudy"]
    assert names(order_stream(stream, "3,2,1,0")) == names(order_stream(stream, "reverse"))
    for bad, message in (("snowy", "unknown scene 'snowy'"), ("4", "out of range"), ("foggy,1", "twice")):
        with pytest.raises(ValueError, match=message):
            order_stream(stream, bad)
