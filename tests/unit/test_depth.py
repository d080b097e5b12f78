import numpy as np
import pytest

from ragstereo.data.formats import FormatError
from ragstereo.inference.geometry import (StereoCamera, depth_from_disparity, flying_pixels, point_cloud, read_calib, read_ply,
                             write_ply)


def test_depth_is_focal_times_baseline_over_disparity():
    cam = StereoCamera(focal=100.0, baseline=0.5)
    depth, valid = depth_from_disparity(np.array([[10.0, 0.0], [-1.0, 25.0]]), cam)
    assert valid.tolist() == [[True, False], [False, True]]
    assert np.allclose(depth, [[5.0, 0.0], [0.0, 2.0]])
    offset = StereoCamera(focal=100.0, baseline=0.5, doffs=15.0)
    assert np.allclose(depth_from_disparity(np.array([[10.0]]), offset)[0], 2.0)


def test_kitti_and_middlebury_calibrations(tmp_path):
    kitti = tmp_path / "calib_cam_to_cam.txt"
    kitti.write_text("calib_time: 09-Jan-2012 13:57:47\n"
                     "P_rect_02: 7.000000e+02 0.0 6.000000e+02 0.0 0.0 7.000000e+02 1.800000e+02 0.0 0.0 0.0 1.0 0.0\n"
                     "P_rect_03: 7.000000e+02 0.0 6.000000e+02 -3.500000e+02 0.0 7.000000e+02 1.800000e+02 0.0 "
                     "0.0 0.0 1.0 0.0\n")
    assert read_calib(kitti) == StereoCamera(700.0, 0.5, 0.0, 600.0, 180.0)
    mb = tmp_path / "calib.txt"
    mb.write_text("cam0=[1000 0 300; 0 1000 200; 0 0 1]\ncam1=[1000 0 310; 0 1000 200; 0 0 1]\ndoffs=10\n"
                  "baseline=200\nwidth=640\n")
    assert read_calib(mb) == StereoCamera(1000.0, 0.2, 10.0, 300.0, 200.0)
    (tmp_path / "other.txt").write_text("nothing=1\n")
    with pytest.raises(FormatError, match="not a KITTI"):
        read_calib(tmp_path / "other.txt")


def test_flying_pixels_sit_on_both_sides_of_a_depth_edge():
    disp = np.full((3, 6), 10.0)
    disp[:, 3:] = 20.0
    flying = flying_pixels(disp, threshold=1.0)
    assert flying[:, 2].all() and flying[:, 3].all() and not flying[:, [0, 1, 4, 5]].any()


def test_a_fronto_parallel_plane_back_projects_to_one_depth():
    cam = StereoCamera(focal=50.0, baseline=0.2, cx=2.0, cy=1.0)
    disp = np.full((3, 5), 4.0)
    image = np.zeros((3, 5, 3))
    image[1, 2] = [1.0, 0.5, 0.0]
    points, colours, dropped = point_cloud(disp, image, cam)
    assert dropped == 0 and len(points) == 15
    assert np.allclose(points[:, 2], 2.5)  # 50 * 0.2 / 4
    centre = points[(points[:, 0] == 0) & (points[:, 1] == 0)]
    assert len(centre) == 1 and colours[7].tolist() == [255, 128, 0]
    assert np.allclose(points[0], [(0 - 2) * 2.5 / 50, (0 - 1) * 2.5 / 50, 2.5])


def test_ply_round_trip(tmp_path):
    points = np.random.default_rng(0).normal(size=(7, 3)).astype(np.float32)
    colours = np.random.default_rng(1).integers(0, 256, (7, 3)).astype(np.uint8)
    write_ply(tmp_path / "c.ply", points, colours)
    assert (tmp_path / "c.ply").read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\nelement vertex 7\n")
    back_points, back_colours = read_ply(tmp_path / "c.ply")
    assert np.array_equal(back_points, points) and np.array_equal(back_colours, colours)


def test_a_camera_needs_a_positive_focal_and_baseline():
    with pytest.raises(ValueError, match="baseline"):
        StereoCamera(focal=100.0, baseline=0.0)
