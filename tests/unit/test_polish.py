"""predict's polish: SGBM's answer competing, local census matching within a few px, at the pair's size."""

from dataclasses import replace

import numpy as np
import pytest

from ragstereo.inference.polish import (PolishSettings, box_mean, census_bits, census_cost, guided_filter, polish,
                                        polish_settings, warp_row, weighted_median)


LOCAL = PolishSettings(sgbm=False, occlusion="network", occlusion_grow=0, passes=1)  # the network's answer alone,
# as it starts, one pass


def _slanted_pair(height=60, width=120, seed=0):
    """A textured left view and the right view it implies for a slanted plane, with that plane's disparity."""
    rng = np.random.default_rng(seed)
    big = rng.random((height, width + 40)).astype(np.float32)
    texture = (big + np.roll(big, 1, 1) + np.roll(big, 1, 0)) / 3  # a little smoothness: sub-pixel reads are meaningful
    xs = np.arange(width, dtype=np.float32)[None, :].repeat(height, 0)
    truth = 8.0 + 4.0 * xs / width + 2.0 * np.arange(height, dtype=np.float32)[:, None] / height
    right_grey = texture[:, 20:20 + width]
    # left(x) = right(x - d): read the right view's texture at x - d
    left_grey = warp_row(texture, xs + 20 - truth)
    as_rgb = lambda g: np.repeat(g[..., None], 3, axis=2)
    return as_rgb(left_grey), as_rgb(right_grey), truth


def test_box_mean_is_the_window_mean_with_edges_replicated():
    x = np.random.default_rng(1).random((9, 13)).astype(np.float32)
    padded = np.pad(x, 2, mode="edge")
    brute = np.array([[padded[i:i + 5, j:j + 5].mean() for j in range(13)] for i in range(9)])
    assert np.abs(box_mean(x, 2) - brute).max() < 1e-6


def test_guided_filter_keeps_a_constant_and_a_copy_of_its_guide():
    guide = np.random.default_rng(2).random((20, 30)).astype(np.float32)
    assert np.abs(guided_filter(guide, np.full_like(guide, 0.7), 3, 0.01) - 0.7).max() < 1e-5
    # filtering the guide itself with a tiny eps returns it (the filter preserves its edges)
    assert np.abs(guided_filter(guide, guide, 2, 1e-8) - guide).max() < 1e-3


def test_census_cost_is_zero_for_the_same_image_and_ignores_gain_and_offset():
    g = np.random.default_rng(3).random((16, 16)).astype(np.float32)
    bits = census_bits(g, 2, 0.03)
    assert bits.shape == (24, 16, 16) and census_cost(bits, g, 2, 0.03).max() == 0
    # census compares neighbours with the centre: a brighter copy costs little, another image a lot
    sharp = census_bits(g, 2, 0.001)
    brighter = census_cost(sharp, 0.5 * g + 0.2, 2, 0.001).mean()
    other = census_cost(sharp, np.random.default_rng(4).random((16, 16)).astype(np.float32), 2, 0.001).mean()
    assert brighter < 0.05 < 0.5 < other


def test_polish_brings_an_answer_off_by_a_px_or_two_back_to_the_truth():
    left, right, truth = _slanted_pair()
    inner = (slice(5, -5), slice(30, -5))  # away from the band the right view does not see
    for off in (1.3, -2.2):
        rough = truth + off
        fine = polish(left, right, rough)
        assert np.abs(rough - truth)[inner].mean() == pytest.approx(abs(off), rel=1e-4)
        assert np.abs(fine - truth)[inner].mean() < 0.2, off


def test_polish_keeps_the_answer_where_no_minimum_lies_inside_its_search():
    flat = np.full((30, 40, 3), 0.5, np.float32)  # no texture: every offset costs the same, none is a minimum
    rough = np.random.default_rng(5).random((30, 40)).astype(np.float32) * 10
    assert np.array_equal(polish(flat, flat, rough, PolishSettings(occlusion="none", median=0)), rough)
    left, right, truth = _slanted_pair()
    inner = (slice(5, -5), slice(30, -5))
    far = polish(left, right, truth + 7.0, replace(LOCAL, search=3))  # the truth out of reach: not found
    assert np.abs(far - truth)[inner].mean() > 3
    wide = polish(left, right, truth + 7.0, replace(LOCAL, search=8))  # a search that reaches the truth finds it
    assert np.abs(wide - truth)[inner].mean() < 0.2


def test_polish_reads_uint8_views_as_floats():
    left, right, truth = _slanted_pair()
    as_uint8 = lambda x: np.round(x * 255).astype(np.uint8)
    a = polish(as_uint8(left), as_uint8(right), truth + 1)
    b = polish(as_uint8(left).astype(np.float32) / 255, as_uint8(right).astype(np.float32) / 255, truth + 1)
    assert np.array_equal(a, b)


def test_polish_refuses_bad_input():
    left, right, truth = _slanted_pair(30, 40)
    with pytest.raises(ValueError, match="differ in size"):
        polish(left, right, truth[:, :-1])
    with pytest.raises(ValueError, match="differ in size"):
        polish(left, right[:, :-1], truth)
    for bad in ({"search": 0}, {"window": 2.5}, {"census": True}, {"eps": 0}, {"softness": -1}, {"hops": (0,)},
                {"occlusion": "mine"}, {"sgbm": 1}, {"occlusion_grow": -1}, {"rounds": -1}, {"median": 1.5}, {"median_sigma": 0},
                {"fill": "nearest"}, {"fill_margin": -1.0}, {"fill_margin": float("nan")}, {"fill_reach": 0},
                {"passes": 0}, {"passes": 1.5}):
        with pytest.raises(ValueError):
            PolishSettings(**bad)
    assert polish_settings(True) == PolishSettings() and polish_settings(False) is None
    with pytest.raises(ValueError, match="polish is"):
        polish_settings("yes")


def _step_pair(height=64, width=128, near=14, far=6, seed=6):
    """A far textured wall and a nearer textured rectangle in front of it, both views rendered from the two
    textures (occlusions exact), with the left view's disparity."""
    rng = np.random.default_rng(seed)
    smooth = lambda t: (t + np.roll(t, 1, 1) + np.roll(t, 1, 0)) / 3
    wall, card = (smooth(rng.random((height, width + 32)).astype(np.float32)) for _ in range(2))
    rows, cols = slice(16, 48), slice(40, 90)
    inside = np.zeros((height, width), bool)
    inside[rows, cols] = True
    truth = np.where(inside, near, far).astype(np.float32)
    left = np.where(inside, card[:, :width], wall[:, :width])
    xr = np.arange(width)
    right = wall[:, xr + far].copy()
    covered = (xr + near >= cols.start) & (xr + near < cols.stop)
    right[rows.start:rows.stop, covered] = card[rows.start:rows.stop][:, (xr + near)[covered]]
    as_rgb = lambda g: np.repeat(g[..., None], 3, axis=2)
    return as_rgb(left), as_rgb(right), truth


def test_propagation_takes_the_surface_s_disparity_in_a_blurred_edge_band():
    left, right, truth = _step_pair()
    blurred = sum(np.roll(truth, k, 1) for k in range(-5, 6)) / 11  # the network's answer: a ramp 10 px wide
    band = (np.abs(blurred - truth) > 1)[:, 20:]  # where the ramp is off by more than a px, past the unseen band
    settings = replace(LOCAL, search=3, window=5, census=3, hops=(2, 4), hop_window=3, occlusion="none")
    local = polish(left, right, blurred, replace(settings, hops=()))[:, 20:]  # offsets the window shares: no cure
    spread = polish(left, right, blurred, settings)[:, 20:]
    err = lambda d: float(np.abs(d - truth[:, 20:])[band].mean())
    assert err(blurred[:, 20:]) > 2 and err(spread) < 0.75 * min(err(local), err(blurred[:, 20:]))


def test_occluded_pixels_take_the_far_surface_s_answer():
    from ragstereo.inference.polish import occluded_mask

    left, right, truth = _step_pair()
    hidden = occluded_mask(truth)  # the band left of the card the right view cannot see, and the left border's
    assert set(np.unique(np.nonzero(hidden)[1])) == set(range(6)) | set(range(32, 40))
    rough = truth + np.random.default_rng(8).normal(0, 0.3, truth.shape).astype(np.float32)
    matched = polish(left, right, rough, replace(LOCAL, occlusion="none"))  # no true match there: a wrong one
    filled = polish(left, right, rough, replace(LOCAL, fill="row"))  # the farther of the nearest seen answers along the row
    assert np.abs(matched - truth)[hidden].mean() > 1.5 and np.abs(filled - truth)[hidden].mean() < 0.4
    assert np.abs(filled - truth)[~hidden].mean() == pytest.approx(np.abs(matched - truth)[~hidden].mean(), abs=0.02)
    kept_hidden = polish(left, right, rough, replace(LOCAL, fill="hidden"))  # the same here: the band's row has the wall
    assert np.abs(kept_hidden - truth)[hidden].mean() < 0.4
    assert np.abs(kept_hidden - truth)[~hidden].mean() == pytest.approx(np.abs(matched - truth)[~hidden].mean(), abs=0.03)


def test_shifted_moves_a_field_and_repeats_its_edge():
    from ragstereo.inference.polish import shifted

    field = np.arange(12, dtype=np.float32).reshape(3, 4)
    assert np.array_equal(shifted(field, 1, 1), [[0, 0, 1, 2], [4, 4, 5, 6], [8, 8, 9, 10]])
    assert np.array_equal(shifted(field, -2, 0), [[8, 9, 10, 11]] * 3)


def test_a_large_pair_is_polished_in_strips_that_answer_as_the_whole(monkeypatch):
    from ragstereo.inference import polish as module

    left, right, truth = _step_pair(height=96)
    rough = truth + np.random.default_rng(7).normal(0, 1.0, truth.shape).astype(np.float32)
    whole = polish(left, right, rough)
    monkeypatch.setattr(module, "STRIP_PIXELS", 128 * 20)  # strips of 20 rows, each reading its reach beyond
    strips = polish(left, right, rough)
    assert np.mean(np.abs(strips - whole) < 1e-4) > 0.999  # the same but for float rounding of the box sums


def test_the_weighted_median_removes_a_lone_wrong_pixel_and_keeps_what_the_image_outlines():
    field = np.where(np.arange(12)[None, :] < 6, 5.0, 20.0).repeat(10, axis=0).astype(np.float32)
    spiked = field.copy()
    spiked[4, 2] = 90.0
    flat = np.zeros_like(field)  # a flat guide: every weight 1, the plain median
    assert np.array_equal(weighted_median(spiked, flat, 2, 0.1), field)  # the step's columns stay where they are
    assert weighted_median(spiked, flat, 0, 0.1) is spiked
    window = np.random.default_rng(3).random((7, 9)).astype(np.float32)
    assert weighted_median(window, np.zeros_like(window), 1, np.inf)[3, 4] == np.median(window[2:5, 3:6])
    pole = np.full((20, 20), 10.0, np.float32)  # a pole 2 px wide, nearer than the wall behind it
    pole[:, 9:11] = 30.0
    outline = np.where(pole > 20, 0.8, 0.2).astype(np.float32)  # and brighter in the left view
    assert np.array_equal(weighted_median(pole, outline, 3, 0.1, rows=7), pole)  # kept, in blocks of 7 rows
    assert (weighted_median(pole, np.zeros_like(pole), 3, 0.1)[:, 9:11] == 10.0).all()  # the plain median erases it


def test_sgbm_s_answer_mends_what_the_search_cannot_reach():
    left, right, truth = _step_pair()
    seen = (slice(4, -4), slice(44, -4))  # right of the card's occluded band and clear of the borders
    wrong = np.full_like(truth, truth.max() + 9.0)  # everywhere 9 px or more off: no offset or hop reaches the truth
    settings = replace(LOCAL, occlusion="none")
    alone = polish(left, right, wrong, settings)
    helped = polish(left, right, wrong, replace(settings, sgbm=True))
    assert np.abs(alone - truth)[seen].mean() > 5 and np.abs(helped - truth)[seen].mean() < 0.3


def test_a_candidate_answer_competes_where_the_search_cannot_reach(monkeypatch):
    from ragstereo.inference import polish as module

    left, right, truth = _step_pair(height=96)
    seen = (slice(4, -4), slice(44, -4))
    wrong = np.full_like(truth, truth.max() + 9.0)  # 9 px or more off: beyond the search and every hop
    settings = replace(LOCAL, occlusion="none")
    helped = polish(left, right, wrong, settings, candidates=(truth + 0.4,))
    assert np.abs(helped - truth)[seen].mean() < 0.3
    assert np.array_equal(polish(left, right, wrong, settings, candidates=(wrong,)), polish(left, right, wrong, settings))
    monkeypatch.setattr(module, "STRIP_PIXELS", 128 * 20)  # the strips read their rows of the candidate
    strips = polish(left, right, wrong, settings, candidates=(truth + 0.4,))
    assert np.mean(np.abs(strips - helped) < 1e-4) > 0.999
    with pytest.raises(ValueError, match="candidates"):
        polish(left, right, wrong, settings, candidates=(truth[:, :-1],))


def test_each_pass_polishes_the_answer_of_the_one_before():
    from ragstereo.inference.polish import classical_answer

    left, right, truth = _step_pair()
    rough = truth + np.random.default_rng(9).normal(0, 1.0, truth.shape).astype(np.float32)
    classical = classical_answer(left, right, rough)  # SGBM answers once, from the network's answer
    one = PolishSettings(passes=1)
    twice = polish(left, right, rough, PolishSettings(passes=2), classical)
    assert np.array_equal(twice, polish(left, right, polish(left, right, rough, one, classical), one, classical))
    assert PolishSettings(passes=2).reach == 2 * one.reach  # strips read as far around as two passes do


def test_sgbm_s_rejects_mark_the_band_the_right_view_does_not_see():
    from ragstereo.inference.polish import classical_answer, occluded_mask

    left, right, truth = _step_pair()
    rejected = classical_answer(left, right, truth) <= 0
    hidden = occluded_mask(truth)[:, 20:]  # the band left of the card (the left border aside)
    assert rejected[:, 20:][hidden].mean() > 0.6 and rejected[:, 20:][~hidden].mean() < 0.05
    rough = truth + np.random.default_rng(8).normal(0, 0.3, truth.shape).astype(np.float32)
    matched = polish(left, right, rough, replace(LOCAL, occlusion="none"))[:, 20:]
    filled = polish(left, right, rough, replace(LOCAL, occlusion="sgbm"))[:, 20:]
    assert np.abs(filled - truth[:, 20:])[hidden].mean() < 0.5 * np.abs(matched - truth[:, 20:])[hidden].mean()


def test_sgbm_s_matches_beyond_the_range_asked_for_are_rejects():
    """SGBM searches its range rounded up to 16 px; what it finds in that padding is not taken."""
    from ragstereo.inference.polish import classical_answer

    rng = np.random.default_rng(3)
    texture = rng.random((48, 160)).astype(np.float32)
    xs = np.arange(120, dtype=np.float32)[None, :].repeat(48, 0)
    right = np.repeat(texture[:, 20:140, None], 3, axis=2)
    left = np.repeat(warp_row(texture, xs + 20 - 20.0)[..., None], 3, axis=2)  # 20 px everywhere
    inside = (slice(8, -8), slice(40, -8))
    low = classical_answer(left, right, np.full((48, 120), 8.0, np.float32))  # range 18 px, searched to 32
    wide = classical_answer(left, right, np.full((48, 120), 12.0, np.float32))  # range 23 px
    assert low.max() <= 18 and (low[inside] == 0).all()
    assert np.abs(wide[inside] - 20).mean() < 0.3


def test_strips_with_sgbm_answer_as_the_whole(monkeypatch):
    from ragstereo.inference import polish as module

    left, right, truth = _step_pair(height=96)
    rough = truth + np.random.default_rng(7).normal(0, 1.0, truth.shape).astype(np.float32)
    settings = PolishSettings(sgbm=True, occlusion="sgbm", occlusion_grow=1)
    whole = polish(left, right, rough, settings)
    monkeypatch.setattr(module, "STRIP_PIXELS", 128 * 20)  # SGBM answers the whole pair once, the strips share it
    assert np.mean(np.abs(polish(left, right, rough, settings) - whole) < 1e-4) > 0.999


def test_a_row_with_nothing_seen_keeps_its_answers():
    flat = np.full((30, 40, 3), 0.5, np.float32)  # SGBM rejects every pixel of a textureless pair
    rough = np.random.default_rng(5).random((30, 40)).astype(np.float32) * 10 + 2
    out = polish(flat, flat, rough, PolishSettings(median=0))
    assert np.array_equal(out, rough)


def _gap_scene():
    """A wall at 10 px with two bars at 30 px in front of it in rows 5-14, 6 px apart: the wall seen between them
    is hidden from the right view (the parallax, 20 px, is wider than the gap). (disparity, seen)."""
    disparity = np.full((20, 80), 10.0, np.float32)
    disparity[5:15, 40:48] = disparity[5:15, 54:62] = 30.0
    seen = np.ones_like(disparity, bool)
    seen[5:15, 48:54] = False
    return disparity, seen


def test_a_gap_narrower_than_the_parallax_takes_the_answer_above_or_below_it():
    from ragstereo.inference.occlusion import covering_disparity, hidden_fill
    from ragstereo.inference.sgbm import fill_gaps

    disparity, seen = _gap_scene()
    guess = np.where(seen, disparity, 0.0)  # what is not seen has no answer of its own
    assert covering_disparity(guess, seen)[7, 50] == 50 - (54 - 30)  # the nearer bar covers it at 26 px and more
    row = fill_gaps(guess, seen)
    assert np.all(row[~seen] == 30.0)  # the row's farther neighbour is a bar: the right view would see the gap
    filled = hidden_fill(guess, seen, row, margin=4.0, reach=32)
    assert np.all(filled[~seen] == 10.0) and np.array_equal(filled[seen], disparity[seen])
    blind = hidden_fill(guess, seen, row, margin=4.0, reach=2)  # the wall above and below lies beyond 2 px
    assert np.all(blind[7:13, 48:54] == 30.0) and np.all(blind[5:7, 48:54] == 10.0)


def test_the_hidden_fill_keeps_an_answer_that_matches_outside_the_right_view():
    from ragstereo.inference.occlusion import hidden_fill
    from ragstereo.inference.sgbm import fill_gaps

    disparity = np.full((6, 40), 12.0, np.float32)
    seen = np.ones_like(disparity, bool)
    seen[:, :8] = False  # the left border: at 12 px these match left of the right view's first column
    filled = hidden_fill(disparity, seen, fill_gaps(disparity, seen), margin=4.0, reach=32)
    assert np.array_equal(filled, disparity)


def test_strips_with_the_hidden_fill_answer_as_the_whole(monkeypatch):
    from ragstereo.inference import polish as module

    left, right, truth = _step_pair(height=96)
    rough = truth + np.random.default_rng(7).normal(0, 1.0, truth.shape).astype(np.float32)
    settings = PolishSettings(fill="hidden", fill_reach=40)  # a column's answers 40 px away: past the strip's 20 rows
    whole = polish(left, right, rough, settings)
    monkeypatch.setattr(module, "STRIP_PIXELS", 128 * 20)
    assert np.mean(np.abs(polish(left, right, rough, settings) - whole) < 1e-4) > 0.999
