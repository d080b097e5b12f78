"""The regions of benchmarks/bench_regions.py on constructed disparities with known answers."""

import numpy as np
import pytest


@pytest.fixture(scope="module")
def bench(benchmark_script):
    return benchmark_script("bench_regions")


def step(width: int = 160, at: int = 100, far: float = 10.0, near: float = 20.0, rows: int = 4) -> np.ndarray:
    disparity = np.full((rows, width), far, np.float32)
    disparity[:, at:] = near
    return disparity


def test_a_step_hides_as_many_background_pixels_as_the_disparities_differ(bench):
    # background x < 100 at 10 px lands on right columns x - 10; the foreground from x = 100 at 20 px lands
    # on x - 20 >= 80, in front: background 90..99 is hidden, and 0..9 falls out of the right view
    occluded = bench.occluded_mask(step(), np.ones((4, 160), bool))
    expected = np.zeros(160, bool)
    expected[:10] = expected[90:100] = True
    assert (occluded == expected).all()


def test_a_slanted_surface_hides_nothing_but_its_left_edge(bench):
    disparity = np.tile(np.linspace(5.0, 25.0, 160, dtype=np.float32), (4, 1))  # 0.126 px a column
    occluded = bench.occluded_mask(disparity, np.ones((4, 160), bool))
    assert not occluded[:, 10:].any() and occluded[:, :5].all()


def test_invalid_pixels_hide_nothing_and_are_never_regions(bench):
    disparity, valid = step(), np.ones((4, 160), bool)
    valid[:, 100:] = False  # no foreground in the ground truth: nothing hides the background
    occluded = bench.occluded_mask(disparity, valid)
    assert not occluded[:, 90:].any() and occluded[:, :10].all()
    assert not bench.edge_mask(disparity, valid).any()


def test_edges_are_the_steps_widened_by_the_radius(bench):
    edges = bench.edge_mask(step(), np.ones((4, 160), bool), radius=3)
    assert (edges[0] == (np.abs(np.arange(160) - 99.5) < 4)).all()
    assert not bench.edge_mask(step(near=10.5), np.ones((4, 160), bool)).any()  # a 0.5 px step is no edge


def test_textureless_is_the_flat_share_of_the_image(bench):
    rng = np.random.default_rng(0)
    left = np.zeros((40, 80, 3), np.float32)
    left[:, 40:] = rng.random((40, 40, 1))  # noise on the right half, flat on the left
    low = bench.textureless_mask(left, np.ones((40, 80), bool), share=0.25)
    assert low.mean() == 0.25 and not low[:, 36:].any()  # a 9 x 9 window from column 36 on sees the noise
