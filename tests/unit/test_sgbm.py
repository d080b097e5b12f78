"""The classical row: OpenCV SGBM's settings, its left-edge padding and its range."""

import numpy as np
import pytest

from ragstereo.inference.sgbm import SgbmSettings, sgbm_disparity

cv2 = pytest.importorskip("cv2")


def shifted_pair(disparity: int, height: int = 64, width: int = 160, seed: int = 0):
    """A textured pair whose every pixel has ``disparity``: left(x) = right(x - d)."""
    rng = np.random.default_rng(seed)
    wide = cv2.GaussianBlur(rng.random((height, width + disparity)).astype(np.float32), (0, 0), 1.0)
    wide = (wide - wide.min()) / (wide.max() - wide.min())
    left = np.repeat(wide[:, :width, None], 3, axis=2)
    right = np.repeat(wide[:, disparity:, None], 3, axis=2)
    return left, right


def test_the_padded_left_band_is_matched_where_opencv_leaves_it_empty():
    left, right = shifted_pair(6)
    padded = sgbm_disparity(left, right, 32, fill=False)
    bare = sgbm_disparity(left, right, 32, fill=False, settings=SgbmSettings(pad_left=False))
    band = (slice(8, -8), slice(8, 30))  # right of the pixels with no partner, left of the range
    assert (bare[band] == 0).all()  # OpenCV matches nothing left of the range
    assert (padded[band] > 0).mean() > 0.95 and np.abs(padded[band] - 6).mean() < 0.3
    inner = (slice(8, -8), slice(40, -8))
    assert np.abs(padded[inner] - bare[inner]).max() < 1e-6  # elsewhere the padding changes nothing


def test_a_dense_answer_on_a_constant_disparity():
    left, right = shifted_pair(10)
    disp = sgbm_disparity(left, right)  # range: a quarter of the width, 40 -> 48
    assert disp.shape == left.shape[:2] and (disp > 0).all()
    assert np.abs(disp[8:-8, 12:-8] - 10).mean() < 0.3


def test_the_range_defaults_to_a_quarter_of_the_width():
    left, right = shifted_pair(50, width=240)
    assert np.abs(sgbm_disparity(left, right)[8:-8, 60:-8] - 50).mean() < 0.5  # 240 / 4 = 60 >= 50
    assert np.abs(sgbm_disparity(left, right, 32)[8:-8, 60:-8] - 50).mean() > 10  # out of a 32 px range


@pytest.mark.parametrize("bad", [dict(p1=32.0, p2=8.0), dict(p1=0.0), dict(mode="fast"), dict(block=4)])
def test_settings_it_cannot_use_are_refused(bad):
    with pytest.raises(ValueError):
        SgbmSettings(**bad)


def test_colour_matching_scales_the_penalties_by_the_channels():
    left, right = shifted_pair(6)
    grey = sgbm_disparity(left, right, 32, settings=SgbmSettings(colour=False))
    rgb = sgbm_disparity(left, right, 32, settings=SgbmSettings(colour=True))
    assert np.abs(grey[8:-8, 8:-8] - rgb[8:-8, 8:-8]).mean() < 0.2  # three equal channels: the same matching
