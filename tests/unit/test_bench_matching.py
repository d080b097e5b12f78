"""The random-dot pairs of benchmarks/bench_matching.py: only a shift tells the views apart."""

import numpy as np
import pytest
import torch


@pytest.fixture(scope="module")
def bench(benchmark_script):
    return benchmark_script("bench_matching")


@pytest.mark.parametrize("sigma", [0.0, 2.0])
@pytest.mark.parametrize("d", [1, 5, 13])
def test_right_view_is_the_left_shifted_by_the_disparity(bench, sigma, d):
    left, right = bench.random_dot_pair(20, 40, float(d), sigma, torch.Generator().manual_seed(0))
    assert left.shape == right.shape == (3, 20, 40)
    torch.testing.assert_close(right[:, :, : 40 - d], left[:, :, d:], atol=1e-5, rtol=0)


def test_half_pixel_disparity_interpolates_between_neighbours(bench):
    left, right = bench.random_dot_pair(8, 30, 2.5, 0.0, torch.Generator().manual_seed(1))
    torch.testing.assert_close(right[:, :, :27], (left[:, :, 2:29] + left[:, :, 3:30]) / 2, atol=1e-5, rtol=0)


def test_score_ignores_the_border_and_the_unseen_strip(bench):
    disp = np.full((40, 60), 7.0, dtype=np.float32)
    disp[:bench.MARGIN] = 100.0  # the top border
    disp[:, -7:] = 100.0         # seen by the left view only
    assert bench.scored(disp, 7.0) == 0.0
    disp[20, 20] = 8.0
    assert bench.scored(disp, 7.0) > 0.0
