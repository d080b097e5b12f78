"""KITTI's 3D object metric on hand-computed cases: rotated-box overlaps and AP at 40 recall points."""

import math

import pytest

from ragstereo.tasks.detection import Object3D, average_precision, bev_corners, iou_3d, iou_bev, kitti_ap_table


def box(x=0.0, z=10.0, ry=0.0, h=1.5, w=1.6, length=4.0, y=1.6, cls="Car", score=None, bbox_height=60.0,
        occluded=0, truncated=0.0):
    return Object3D(cls, truncated, occluded, 0.0, (100.0, 100.0, 200.0, 100.0 + bbox_height), (h, w, length),
                    (x, y, z), ry, score)


def test_the_footprint_of_an_unrotated_box_spans_its_length_along_x():
    xs, zs = zip(*bev_corners(box(x=1.0, z=10.0)))
    assert (min(xs), max(xs), min(zs), max(zs)) == pytest.approx((-1.0, 3.0, 9.2, 10.8))


def test_identical_boxes_overlap_fully_and_a_turned_half_box_does_not():
    assert iou_bev(box(), box()) == pytest.approx(1.0) and iou_3d(box(), box()) == pytest.approx(1.0)
    assert iou_bev(box(), box(ry=math.pi)) == pytest.approx(1.0)  # the same footprint facing back
    # moved half its length along its heading: half of each overlaps, 0.5 / (2 - 0.5) = 1/3
    assert iou_bev(box(), box(x=2.0)) == pytest.approx(1 / 3)
    assert iou_bev(box(), box(x=4.0)) == pytest.approx(0.0, abs=1e-12)  # touching edges share no area


def test_a_square_turned_45_degrees_overlaps_as_an_octagon():
    square = dict(w=2.0, length=2.0)
    # the octagon where a 2 x 2 square and itself turned by 45 degrees meet has area 8 (sqrt 2 - 1)
    inter = 8 * (math.sqrt(2) - 1)
    assert iou_bev(box(**square), box(ry=math.pi / 4, **square)) == pytest.approx(inter / (8 - inter))
    assert iou_bev(box(**square), box(ry=math.pi / 2, **square)) == pytest.approx(1.0)


def test_the_3d_overlap_multiplies_the_footprints_by_the_heights():
    # same footprint, one box lifted by half its height (y points down: smaller y is higher)
    assert iou_3d(box(), box(y=1.6 - 0.75)) == pytest.approx(1 / 3)
    assert iou_3d(box(), box(y=1.6 - 1.5)) == pytest.approx(0.0, abs=1e-12)
    # half the footprint shared and half the height: a quarter of a volume, over 2 - 1/4 volumes
    assert iou_3d(box(), box(x=2.0, y=1.6 - 0.75)) == pytest.approx(0.25 / 1.75)


def test_ap_of_perfect_detections_is_one_and_of_none_zero():
    truth = [[box(x=0.0), box(x=10.0)], [box(x=-5.0)]]
    perfect = [[box(x=0.0, score=0.9), box(x=10.0, score=0.8)], [box(x=-5.0, score=0.7)]]
    assert average_precision(truth, perfect) == pytest.approx(1.0)
    assert average_precision(truth, [[], []]) == 0.0
    assert kitti_ap_table(truth, perfect)["bev"] == {"easy": 100.0, "moderate": 100.0, "hard": 100.0}


def test_a_box_0_8_m_off_along_its_length_misses_kittis_overlap_and_meets_the_loose_one():
    truth, found = [[box()]], [[box(x=0.8, score=0.9)]]
    assert iou_bev(truth[0][0], found[0][0]) == pytest.approx(3.2 / 4.8)  # between 0.5 and 0.7
    table = kitti_ap_table(truth, found)
    assert table["3d"]["moderate"] == 0.0 and table["bev"]["moderate"] == 0.0
    assert table["3d_loose"]["moderate"] == pytest.approx(100.0) and table["bev_loose"]["hard"] == pytest.approx(100.0)
    # a pedestrian's loose overlap is 0.25: a third of a footprint is enough
    people = [[box(cls="Pedestrian")]], [[box(x=2.0, cls="Pedestrian", score=0.5)]]
    assert kitti_ap_table(*people, cls="Pedestrian")["bev_loose"]["easy"] == pytest.approx(100.0)
    assert kitti_ap_table(*people, cls="Pedestrian")["bev"]["easy"] == 0.0


def test_ap_counts_a_false_positive_ranked_first_and_half_the_recall():
    truth = [[box(x=0.0)]]
    # a false detection scored above the true one: precision 1/2 at recall 1, so every recall point 0.5
    assert average_precision(truth, [[box(x=30.0, score=0.9), box(x=0.0, score=0.5)]]) == pytest.approx(0.5)
    # ranked below it, the false one costs nothing: the precision at recall 1 is already 1
    assert average_precision(truth, [[box(x=30.0, score=0.1), box(x=0.0, score=0.5)]]) == pytest.approx(1.0)
    # two boxes, one found: recall stops at 1/2, 20 of 40 points at precision 1
    assert average_precision([[box(x=0.0), box(x=10.0)]], [[box(x=0.0, score=0.5)]]) == pytest.approx(0.5)
    # a detection at an overlap of 1/3 is a miss at the car threshold 0.7 and a hit at 0.3
    assert average_precision(truth, [[box(x=2.0, score=0.5)]], kind="bev") == 0.0
    assert average_precision(truth, [[box(x=2.0, score=0.5)]], kind="bev", threshold=0.3) == pytest.approx(1.0)


def test_difficulties_ignore_what_they_do_not_count():
    small = box(x=10.0, bbox_height=30.0)  # under easy's 40 px, within moderate's 25 px
    truth = [[box(x=0.0), small]]
    found_both = [[box(x=0.0, score=0.9), box(x=10.0, score=0.8, bbox_height=30.0)]]
    found_big = [[box(x=0.0, score=0.9)]]
    # easy: the small car is ignored, so finding it is not a false positive and missing it no miss
    assert average_precision(truth, found_both, difficulty="easy") == pytest.approx(1.0)
    assert average_precision(truth, found_big, difficulty="easy") == pytest.approx(1.0)
    assert average_precision(truth, found_big, difficulty="moderate") == pytest.approx(0.5)
    # a van is neither a car to find nor a wrong car detection; another class's box is nothing at all
    van_truth = [[box(x=0.0), box(x=10.0, cls="Van")]]
    assert average_precision(van_truth, found_both) == pytest.approx(1.0)
    # no counted car at all: AP is not defined
    assert math.isnan(average_precision([[box(cls="Pedestrian")]], [[]]))


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="images of ground truth"):
        average_precision([[box()]], [])
    with pytest.raises(ValueError, match="difficulty must be one of"):
        average_precision([[box()]], [[]], difficulty="extreme")


def test_smaller_images_scale_the_least_heights_and_a_height_per_image_is_read():
    small = box(x=10.0, bbox_height=15.0)  # 15 px: under moderate's 25 px in KITTI's 375 rows, over it in 150 rows
    truth, found_big = [[box(x=0.0), small]], [[box(x=0.0, score=0.9)]]
    assert average_precision(truth, found_big, difficulty="moderate") == pytest.approx(1.0)
    assert average_precision(truth, found_big, difficulty="moderate", height_scale=150 / 375) == pytest.approx(0.5)
    assert average_precision(truth * 2, found_big * 2, difficulty="moderate",
                             height_scale=[1.0, 150 / 375]) == pytest.approx(26 / 40)  # recall 2/3: 26 of 40 points
    with pytest.raises(ValueError, match="height scales"):
        average_precision(truth, found_big, height_scale=[1.0, 1.0])
