import numpy as np
import pytest
from PIL import Image

from ragstereo.data import formats
from ragstereo.data.formats import FormatError


@pytest.fixture
def disparity():
    rng = np.random.default_rng(0)
    d = rng.uniform(0.5, 120.0, (13, 17)).astype(np.float32)
    valid = rng.random((13, 17)) > 0.2
    return d, valid


def test_kitti_png_round_trip_within_quantisation(tmp_path, disparity):
    d, valid = disparity
    path = tmp_path / "d.png"
    formats.write_kitti_disparity(path, d, valid)
    back, back_valid = formats.read_kitti_disparity(path)
    assert back.dtype == np.float32 and back.shape == d.shape
    np.testing.assert_array_equal(back_valid, valid)
    assert np.abs(back[valid] - d[valid]).max() <= 0.5 / 256 + 1e-6
    assert np.all(back[~valid] == 0)


def test_kitti_png_known_codes(tmp_path):
    path = tmp_path / "k.png"
    formats.write_kitti_disparity(path, np.array([[1.0, 0.0, 2.5, 1e-4]]))
    p = np.asarray(Image.open(path))
    assert p.dtype == np.uint16
    # 1 px -> 256, invalid -> 0, 2.5 -> 640, a tiny valid disparity is kept valid as code 1
    assert p.tolist() == [[256, 0, 640, 1]]


def test_kitti_png_rejects_unrepresentable(tmp_path):
    with pytest.raises(ValueError):
        formats.write_kitti_disparity(tmp_path / "x.png", np.array([[300.0]]))
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("channels", [1, 3])
def test_pfm_round_trip_both_byte_orders(tmp_path, little_endian, channels):
    rng = np.random.default_rng(1)
    shape = (7, 5) if channels == 1 else (7, 5, 3)
    arr = rng.normal(size=shape).astype(np.float32)
    path = tmp_path / "a.pfm"
    formats.write_pfm(path, arr, little_endian=little_endian)
    np.testing.assert_array_equal(formats.read_pfm(path), arr)


def test_pfm_rows_are_stored_bottom_up(tmp_path):
    path = tmp_path / "rows.pfm"
    path.write_bytes(b"Pf\n2 2\n-1.0\n" + np.array([1, 2, 3, 4], "<f4").tobytes())
    # the first stored row is the bottom of the image
    np.testing.assert_array_equal(formats.read_pfm(path), [[3, 4], [1, 2]])


def test_pfm_big_endian_file_written_by_hand(tmp_path):
    path = tmp_path / "be.pfm"
    path.write_bytes(b"Pf\n1 1\n1.0\n" + np.array([7.5], ">f4").tobytes())
    assert formats.read_pfm(path)[0, 0] == 7.5


def test_pfm_disparity_marks_inf_invalid(tmp_path, disparity):
    d, valid = disparity
    formats.write_disparity(tmp_path / "d.pfm", d, valid)
    back, back_valid = formats.read_pfm_disparity(tmp_path / "d.pfm")
    np.testing.assert_array_equal(back_valid, valid)
    np.testing.assert_array_equal(back[valid], d[valid])


def test_npy_round_trip(tmp_path, disparity):
    d, valid = disparity
    formats.write_disparity(tmp_path / "d.npy", d, valid)
    back, back_valid = formats.read_npy_disparity(tmp_path / "d.npy")
    np.testing.assert_array_equal(back_valid, valid)
    np.testing.assert_array_equal(back[valid], d[valid])


def test_vkitti2_depth_to_disparity_known_answer(tmp_path):
    depth_cm = np.array([[0, 100, 1000, 65535]], dtype=np.uint16)
    Image.fromarray(depth_cm).save(tmp_path / "depth.png")
    d, valid = formats.read_vkitti2_disparity(tmp_path / "depth.png")
    fb = 725.0087 * 0.532725
    assert valid.tolist() == [[False, True, True, True]]
    np.testing.assert_allclose(d[0, 1:], [fb / 1.0, fb / 10.0, fb / 655.35], rtol=1e-6)
    assert d[0, 0] == 0


def test_cityscapes_known_answer(tmp_path):
    Image.fromarray(np.array([[0, 1, 257, 513]], dtype=np.uint16)).save(tmp_path / "c.png")
    d, valid = formats.read_cityscapes_disparity(tmp_path / "c.png")
    # p = 1 decodes to d = 0, which is no usable disparity
    assert valid.tolist() == [[False, False, True, True]]
    np.testing.assert_allclose(d[0], [0, 0, 1.0, 2.0])


def test_colour_png_is_a_viewable_rgb_image(tmp_path, disparity):
    d, valid = disparity
    formats.write_color_disparity(tmp_path / "c.png", d, valid)
    img = Image.open(tmp_path / "c.png")
    assert img.mode == "RGB" and img.size == (17, 13)
    arr = np.asarray(img)
    assert np.all(arr[~valid] == 0)
    assert arr[valid].max() > 100


def test_image_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    img = rng.random((6, 9, 3))
    formats.write_image(tmp_path / "i.png", img)
    back = formats.read_image(tmp_path / "i.png")
    assert np.abs(back - img).max() <= 0.5 / 255 + 1e-6


# ----------------------------------------------------------------------------------------------
# Bad input: each kind names the file and raises FormatError


def test_missing_file(tmp_path):
    for reader in (formats.read_kitti_disparity, formats.read_pfm, formats.read_image,
                   formats.read_npy_disparity):
        with pytest.raises(FormatError, match="no such file") as info:
            reader(tmp_path / "nope.png")
        assert "nope.png" in str(info.value)


def test_a_folder_given_as_an_image_is_named_as_one(tmp_path):
    with pytest.raises(FormatError, match="a folder, not an image file"):
        formats.read_image(tmp_path)


def test_corrupt_png(tmp_path):
    path = tmp_path / "bad.png"
    path.write_bytes(b"this is not a png at all")
    with pytest.raises(FormatError, match="bad.png"):
        formats.read_kitti_disparity(path)
    with pytest.raises(FormatError, match="bad.png"):
        formats.read_image(path)


def test_truncated_png(tmp_path, disparity):
    path = tmp_path / "t.png"
    formats.write_kitti_disparity(path, *disparity)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match="t.png"):
        formats.read_kitti_disparity(path)


def test_wrong_kind_png(tmp_path):
    path = tmp_path / "rgb.png"
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(path)
    with pytest.raises(FormatError, match="16-bit"):
        formats.read_kitti_disparity(path)
    with pytest.raises(FormatError, match="16-bit"):
        formats.read_vkitti2_disparity(path)


def test_bad_pfm_header(tmp_path):
    path = tmp_path / "h.pfm"
    path.write_bytes(b"P6\n2 2\n255\n" + bytes(12))
    with pytest.raises(FormatError, match="bad header"):
        formats.read_pfm(path)


def test_truncated_pfm(tmp_path):
    path = tmp_path / "t.pfm"
    formats.write_pfm(path, np.ones((4, 4), np.float32))
    path.write_bytes(path.read_bytes()[:-5])
    with pytest.raises(FormatError, match="truncated"):
        formats.read_pfm(path)


def test_colour_pfm_is_not_a_disparity(tmp_path):
    formats.write_pfm(tmp_path / "c.pfm", np.ones((2, 2, 3), np.float32))
    with pytest.raises(FormatError, match="colour"):
        formats.read_pfm_disparity(tmp_path / "c.pfm")


def test_npy_with_objects_is_refused(tmp_path):
    path = tmp_path / "o.npy"
    np.save(path, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(FormatError, match="o.npy"):
        formats.read_npy_disparity(path)


def test_unknown_formats():
    with pytest.raises(ValueError, match="unknown disparity format"):
        formats.read_disparity("x", "exr")
    with pytest.raises(ValueError, match="png, pfm or npy"):
        formats.write_disparity("x.tiff", np.ones((2, 2)))


def test_staged_directory_appears_whole_or_not_at_all(tmp_path):
    from ragstereo.data.formats import staged_directory

    out = tmp_path / "out"
    with pytest.raises(RuntimeError):
        with staged_directory(out) as tmp:
            (tmp / "half.txt").write_text("x")
            raise RuntimeError("interrupted")
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with staged_directory(out) as tmp:
        (tmp / "a.txt").write_text("a")
    assert (out / "a.txt").read_text() == "a"
    with pytest.raises(FileExistsError, match="a.txt"):  # replace deletes only what it wrote before
        with staged_directory(out, replace=True) as tmp:
            (tmp / "b.txt").write_text("b")
    assert sorted(p.name for p in out.iterdir()) == ["a.txt"]
    with staged_directory(out, replace=True, owned=lambda old: {"a.txt"}) as tmp:
        (tmp / "b.txt").write_text("b")
    assert sorted(p.name for p in out.iterdir()) == ["b.txt"]
    with pytest.raises(OSError):  # without replace, a non-empty folder is never overwritten
        with staged_directory(out) as tmp:
            (tmp / "c.txt").write_text("c")
    assert sorted(p.name for p in out.iterdir()) == ["b.txt"]


def test_staged_directory_keeps_a_concurrent_writers_finished_copy(tmp_path):
    from ragstereo.data.formats import staged_directory

    out = tmp_path / "out"

    def finished(path):
        return (path / "done").is_file()

    with staged_directory(out, finished=finished) as tmp:
        (tmp / "mine.txt").write_text("mine")
        out.mkdir()  # another process renders the same content and puts it in place first
        (out / "done").write_text("theirs")
    assert sorted(p.name for p in out.iterdir()) == ["done"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # our temporary folder is gone
    with pytest.raises(OSError):  # a folder that is not a finished copy still stops us
        with staged_directory(tmp_path / "other", finished=finished) as tmp:
            (tmp_path / "other").mkdir()
            (tmp_path / "other" / "half.txt").write_text("x")
    assert sorted(p.name for p in (tmp_path / "other").iterdir()) == ["half.txt"]


@pytest.mark.parametrize("header", [b"Pf\r\n5 3\r\n-1.0\r\n", b"Pf\n5 3\n-1.0 \n", b"Pf \n 5 3\n-1.000000\n"])
def test_pfm_headers_with_cr_lf_and_spaces_read_the_same_data(tmp_path, header):
    a = np.random.default_rng(0).random((3, 5)).astype(np.float32)
    (tmp_path / "a.pfm").write_bytes(header + np.flipud(a).astype("<f4").tobytes())
    assert np.array_equal(formats.read_pfm(tmp_path / "a.pfm"), a)


@pytest.mark.parametrize("scale", [b"nan", b"inf", b"-inf", b"1e999", b"0"])
def test_pfm_scale_must_be_finite_and_non_zero(tmp_path, scale):
    (tmp_path / "a.pfm").write_bytes(b"Pf\n2 2\n" + scale + b"\n" + bytes(16))
    with pytest.raises(formats.FormatError, match="scale"):
        formats.read_pfm(tmp_path / "a.pfm")


@pytest.mark.parametrize("extra", [b"xyzw", b"", b"\n"])
def test_pfm_data_length_must_be_exact(tmp_path, extra):
    body = bytes(4 * 6)
    data = body + extra if extra else body[:-4]
    (tmp_path / "a.pfm").write_bytes(b"Pf\n3 2\n-1.0\n" + data)
    with pytest.raises(formats.FormatError, match="expected for 3 x 2 x 1"):
        formats.read_pfm(tmp_path / "a.pfm")


def test_an_image_bomb_is_a_format_error(tmp_path, monkeypatch):
    Image.new("RGB", (64, 64)).save(tmp_path / "big.png")
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 100)  # 64 x 64 is then over twice the limit
    with pytest.raises(FormatError, match="too large"):
        formats.read_image(tmp_path / "big.png")


def test_npy_header_promising_more_data_than_the_file_holds_is_refused_before_allocating(tmp_path):
    path = tmp_path / "huge.npy"
    with open(path, "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, {"descr": "<f4", "fortran_order": False, "shape": (200000, 200000)})
        fh.write(bytes(64))
    with pytest.raises(FormatError, match="header describes 160000000000 bytes"):
        formats.read_npy_disparity(path)


def test_error_colours_follow_the_d1_threshold_on_a_log_scale():
    target = np.array([[10.0, 10.0, 10.0, 100.0, 0.0]])
    pred = np.array([[10.0, 12.0, 14.0, 104.0, 5.0]])  # errors 0, 2, 4, 4 (4 % of 100), no ground truth
    rgb = formats.colorize_error(pred, target, target > 0)
    assert rgb[0, 0].tolist() == [49, 54, 149]          # no error: the coolest bin
    assert rgb[0, 1].tolist() == [224, 243, 248]        # 2/3 of the threshold: just below 1
    assert rgb[0, 2].tolist() == [254, 224, 144]        # 4 px and 40 %: over both, 4/3 of the threshold
    assert rgb[0, 3].tolist() == [224, 243, 248]        # 4 px but 4 % of 100: under the 5 % threshold
    assert rgb[0, 4].tolist() == [0, 0, 0]


def test_a_disparity_pfm_of_the_wrong_byte_order_or_absurd_values_is_refused(tmp_path):
    from ragstereo.data.formats import FormatError, read_pfm_disparity, write_pfm

    disparity = np.full((4, 6), 12.5, np.float32)
    write_pfm(tmp_path / "ok.pfm", disparity)
    raw = (tmp_path / "ok.pfm").read_bytes()
    header_end = len(raw) - 4 * disparity.size
    (tmp_path / "flipped.pfm").write_bytes(raw[:header_end].replace(b"-1", b"1") + raw[header_end:])  # scale sign lies
    write_pfm(tmp_path / "huge.pfm", np.full((4, 6), 1e30, np.float32))
    assert read_pfm_disparity(tmp_path / "ok.pfm")[0].max() == 12.5
    with pytest.raises(FormatError, match="byte order flipped"):
        read_pfm_disparity(tmp_path / "flipped.pfm")
    with pytest.raises(FormatError, match="above the 65536 px"):
        read_pfm_disparity(tmp_path / "huge.pfm")
