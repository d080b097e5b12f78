"""The random-dot planes source: its range, its determinism, and views its ground truth explains."""

import numpy as np
import torch

from ragstereo.data.synthetic import DOTS, DOTS_SURFACES, RENDER_SIZES, SceneSpec, occlusion_mask, render_stereo_pair
from ragstereo.data.synthetic.dots import RANGE_OF_WIDTH, planes_disparity
from ragstereo.tasks.losses import warp_right_to_left

SPEC = SceneSpec("dots", "neutral", (DOTS,))
SURFACES = SceneSpec("dots", "neutral", (DOTS_SURFACES,))
CAM = RENDER_SIZES["cpu"].camera()


def test_planes_stay_within_the_range_and_spread_over_it():
    rng = np.random.default_rng(0)
    maps = [planes_disparity(rng, 120, 264)[0] for _ in range(40)]
    values = np.concatenate([m.ravel() for m in maps])
    assert values.min() >= 0 and values.max() <= RANGE_OF_WIDTH * 264
    counts, _ = np.histogram(values, bins=6, range=(0, RANGE_OF_WIDTH * 264))
    assert counts.min() > 0.03 * values.size  # every sixth of the range is well represented
    assert np.mean([len(np.unique(np.round(m))) > 8 for m in maps]) > 0.9  # slanted: not one value per plane


def test_a_dots_pair_is_deterministic_and_has_the_rendered_pairs_keys():
    a, b = render_stereo_pair(SPEC, CAM, 3, 5), render_stereo_pair(SPEC, CAM, 3, 5)
    other = render_stereo_pair(SPEC, CAM, 3, 6)
    assert np.array_equal(a["left"], b["left"]) and np.array_equal(a["disparity"], b["disparity"])
    assert not np.array_equal(a["disparity"], other["disparity"])
    assert a["left"].shape == (120, 264, 3) and a["disparity"].shape == (120, 264) and a["valid"].all()
    assert 0 <= a["left"].min() and a["left"].max() <= 1 and a["road_type"] == DOTS
    seen = a["disparity"] > 0.25
    assert np.allclose(a["depth"][seen] * a["disparity"][seen], CAM.focal * CAM.baseline, rtol=1e-4)


def test_the_right_view_warped_by_the_ground_truth_rebuilds_the_left_where_both_see():
    for index in range(4):
        pair = render_stereo_pair(SPEC, CAM, 0, index)
        left, right = (torch.from_numpy(pair[k]).permute(2, 0, 1).float()[None] for k in ("left_clean", "right_clean"))
        disparity = torch.from_numpy(pair["disparity"])[None]
        both = ~occlusion_mask(pair["disparity"], pair["valid"], pair["disparity_right"])
        both[:, :36] = False  # the left border: the right view never saw it
        assert both.mean() > 0.5

        def error(offset: float) -> float:
            rebuilt = warp_right_to_left(right, disparity + offset)[0][0]
            return float(np.median((rebuilt - left[0]).abs().mean(0).numpy()[both]))

        # dots resampled twice (bilinear) do not come back exactly, but one pixel off they do not line up
        assert error(0) < 0.5 * error(1) and error(0) < 0.5 * error(-1)


def test_each_plane_has_dots_of_its_own_and_faint_ones_occur():
    from ragstereo.data.synthetic.dots import MIN_CONTRAST, _style

    rng = np.random.default_rng(0)
    contrasts = np.array([_style(rng)[2] for _ in range(2000)])
    assert contrasts.min() >= MIN_CONTRAST and contrasts.max() <= 1
    assert 0.4 < np.mean(contrasts < np.sqrt(MIN_CONTRAST)) < 0.6  # log-uniform: half below the geometric middle
    ratios = []
    for index in range(8):
        left = render_stereo_pair(SURFACES, CAM, 1, index)["left_clean"].mean(-1)
        blocks = left[:120, :264].reshape(15, 8, 33, 8).transpose(0, 2, 1, 3).reshape(15 * 33, 64).std(1)
        ratios.append(np.percentile(blocks, 90) / max(np.percentile(blocks, 10), 1e-3))
    # one texture over the whole image keeps the blocks' contrast within a factor of 3 (1.2-2.8 for these pairs)
    assert np.mean(np.array(ratios) > 3) >= 0.5
    plain, surfaces = render_stereo_pair(SPEC, CAM, 1, 0), render_stereo_pair(SURFACES, CAM, 1, 0)
    assert np.array_equal(plain["disparity"], surfaces["disparity"])  # the same planes, other dots and a camera
    assert np.array_equal(plain["left"], plain["left_clean"])
    assert not np.array_equal(surfaces["left"], surfaces["left_clean"])
    assert surfaces["road_type"] == DOTS_SURFACES


def test_photo_planes_share_the_planes_and_carry_photographs_the_ground_truth_aligns():
    from ragstereo.data.synthetic import PHOTO_PLANES
    from ragstereo.data.synthetic.photos import PHOTOS

    assert not any("motorcycle" in name for name in PHOTOS)  # the real pair the benchmarks score
    photo_spec = SceneSpec("dots", "neutral", (PHOTO_PLANES,))  # the same name: the same planes
    plain, photo = render_stereo_pair(SPEC, CAM, 2, 0), render_stereo_pair(photo_spec, CAM, 2, 0)
    assert np.array_equal(plain["disparity"], photo["disparity"]) and photo["road_type"] == PHOTO_PLANES
    assert np.array_equal(photo["left"], render_stereo_pair(photo_spec, CAM, 2, 0)["left"])  # deterministic
    assert not np.array_equal(photo["left"], photo["left_clean"])  # the cameras
    # photographs are smooth where dots are not: neighbouring pixels agree far more
    step = [np.median(np.abs(np.diff(p["left_clean"].mean(-1), axis=1))) for p in (plain, photo)]
    assert step[1] < 0.5 * step[0]
    left, right = (torch.from_numpy(photo[k]).permute(2, 0, 1).float()[None] for k in ("left_clean", "right_clean"))
    disparity = torch.from_numpy(photo["disparity"])[None]
    both = ~occlusion_mask(photo["disparity"], photo["valid"], photo["disparity_right"])
    both[:, :36] = False

    def error(offset: float) -> float:
        rebuilt = warp_right_to_left(right, disparity + offset)[0][0]
        return float(np.mean((rebuilt - left[0]).abs().mean(0).numpy()[both]))

    assert error(0) < 0.6 * error(2) and error(0) < 0.6 * error(-2)
