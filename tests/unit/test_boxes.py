"""Pictures of 3D boxes: the edges land where the corners project, the bird's-eye view puts a box at its
place, and boxes behind the camera are left out."""

import math

import numpy as np

from ragstereo.inference.boxes import COLOURS, FRONT, draw_bev, draw_boxes
from ragstereo.tasks.centres import project
from ragstereo.tasks.detection import Object3D, bev_corners, box_corners

P2 = np.array([[100.0, 0.0, 80.0, 0.0], [0.0, 100.0, 40.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


def car(x=0.0, z=10.0, heading=0.0):
    return Object3D("Car", 0.0, 0, 0.0, (0, 0, 0, 0), (1.5, 1.6, 4.0), (x, 1.6, z), heading)


def test_the_corners_are_the_footprint_below_and_the_same_a_height_above():
    corners = box_corners(car(heading=0.4))
    assert [(x, z) for x, _, z in corners[:4]] == bev_corners(car(heading=0.4)) == [(x, z) for x, _, z in corners[4:]]
    assert {y for _, y, _ in corners[:4]} == {1.6} and all(math.isclose(y, 0.1) for _, y, _ in corners[4:])


def test_the_edges_are_drawn_through_the_projected_corners_and_the_front_in_white():
    box = car()
    picture = draw_boxes(np.zeros((80, 160, 3), np.uint8), [box], P2)
    assert picture.shape == (80, 160, 3) and picture.dtype == np.uint8
    for corner in box_corners(box):
        u, v, _ = project(P2, corner)
        patch = picture[max(int(v) - 1, 0):int(v) + 2, max(int(u) - 1, 0):int(u) + 2].reshape(-1, 3)
        assert patch.any(axis=1).any(), corner  # a line ends at every corner
    colours = {tuple(c) for c in picture.reshape(-1, 3)}
    assert COLOURS["Car"] in colours and FRONT in colours
    behind = draw_boxes(np.zeros((80, 160, 3), np.uint8), [car(z=-5.0)], P2)
    assert not behind.any()


def test_the_birds_eye_view_puts_a_box_where_it_stands():
    empty = draw_bev([], reach=40.0, side=20.0, px_per_m=4.0)
    picture = draw_bev([car(x=5.0, z=20.0)], reach=40.0, side=20.0, px_per_m=4.0)
    assert picture.shape == (160, 160, 3)
    changed = np.argwhere((picture != empty).any(axis=2))
    rows, cols = changed[:, 0], changed[:, 1]
    # x 5 m right of the camera, z 20 m ahead: column (5 + 20) * 4 = 100, row 160 - 20 * 4 = 80; the car is
    # 4 m long along x and 1.6 m wide along z
    assert abs(cols.mean() - 100) < 2 and abs(rows.mean() - 80) < 2
    assert 16 <= cols.max() - cols.min() <= 18 and rows.max() - rows.min() <= 8  # the front line is 2 px wide
