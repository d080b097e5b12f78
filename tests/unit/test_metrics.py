import math

import numpy as np
import pytest
import torch

from ragstereo.tasks import metrics


def test_epe_and_d1_hand_computed():
    target = torch.tensor([[10.0, 100.0, 50.0, 0.0]])
    pred = torch.tensor([[14.0, 104.0, 50.5, 7.0]])
    # pixel 3 is invalid (d = 0); errors 4, 4, 0.5
    assert metrics.epe(pred, target) == pytest.approx((4 + 4 + 0.5) / 3)
    # 4 > 3 and 4 > 0.5 (5 % of 10): outlier; 4 > 3 but 4 < 5 (5 % of 100): not; 0.5: not
    assert metrics.d1_all(pred, target) == pytest.approx(1 / 3)
    assert metrics.bad_n(pred, target, n=1.0) == pytest.approx(2 / 3)


def test_valid_mask_is_respected():
    target = torch.ones(2, 2) * 5
    pred = torch.tensor([[5.0, 15.0], [5.0, 5.0]])
    valid = torch.tensor([[True, False], [True, True]])
    assert metrics.epe(pred, target, valid) == 0.0
    assert metrics.epe(pred, target) == pytest.approx(2.5)


def test_per_image_versus_pooled_averaging():
    target = torch.zeros(2, 1, 4)
    target[0, 0, :1] = 10  # image 0: one valid pixel, error 8
    target[1, 0, :] = 10   # image 1: four valid pixels, error 0
    pred = target.clone()
    pred[0, 0, 0] = 18
    assert metrics.epe(pred, target, reduction="image") == pytest.approx((8 + 0) / 2)
    assert metrics.epe(pred, target, reduction="pooled") == pytest.approx(8 / 5)


def test_images_without_valid_pixels_are_skipped():
    target = torch.zeros(2, 2, 2)
    target[1] = 4
    pred = target + 1
    assert metrics.epe(pred, target) == pytest.approx(1.0)
    assert math.isnan(metrics.epe(pred[:1], target[:1]))


def test_meter_matches_per_image_mean():
    rng = np.random.default_rng(0)
    t = torch.tensor(rng.uniform(1, 50, (5, 6, 7)))
    p = t + torch.tensor(rng.normal(0, 3, (5, 6, 7)))
    meter = metrics.StereoMeter()
    meter.update(p[:2], t[:2])
    meter.update(p[2:], t[2:])
    res = meter.result()
    assert res["images"] == 5
    assert res["epe"] == pytest.approx(metrics.epe(p, t))
    assert res["d1"] == pytest.approx(metrics.d1_all(p, t))


def test_shape_mismatch_raises():
    with pytest.raises(ValueError, match="differ"):
        metrics.epe(torch.zeros(2, 3), torch.zeros(3, 2))


def test_fae_bwt_hand_computed():
    nan = float("nan")
    e = [[1.0, nan, nan],
         [1.5, 2.0, nan],
         [2.0, 2.5, 3.0]]
    assert metrics.final_average_error(e) == pytest.approx((2.0 + 2.5 + 3.0) / 3)
    # forgetting: (2.0 - 1.0) + (2.5 - 2.0) over two scenes
    assert metrics.backward_transfer(e) == pytest.approx(0.75)


def test_bwt_is_zero_without_forgetting_and_negative_with_improvement():
    assert metrics.backward_transfer([[1.0, 0], [1.0, 2.0]]) == 0.0
    assert metrics.backward_transfer([[1.0, 0], [0.5, 2.0]]) == pytest.approx(-0.5)
    assert metrics.backward_transfer([[3.0]]) == 0.0


def test_arr_excludes_first_scene():
    assert metrics.average_reuse_rate([0, 50, 90], [100, 100, 100]) == pytest.approx((0.5 + 0.9) / 2)
    assert metrics.average_reuse_rate([0], [100]) == 0.0
    with pytest.raises(ValueError):
        metrics.average_reuse_rate([0, 1], [1])


def test_result_matrix_must_be_square():
    with pytest.raises(ValueError, match="square"):
        metrics.final_average_error([[1.0, 2.0]])


def test_benchmark_metrics_known_answers():
    from ragstereo.tasks.metrics import benchmark_metrics, error_quantile, rms

    target = torch.tensor([[10.0, 10.0, 10.0, 10.0, 10.0]])
    pred = torch.tensor([[10.0, 10.4, 11.5, 13.0, 20.0]])  # errors 0, 0.4, 1.5, 3, 10
    assert rms(pred, target) == pytest.approx(math.sqrt((0 + 0.16 + 2.25 + 9 + 100) / 5))
    # numpy-style linear quantile over the five errors [0, 0.4, 1.5, 3, 10]: 0.9 -> 3 + 0.6 * 7
    assert error_quantile(pred, target, q=0.9) == pytest.approx(7.2)
    m = benchmark_metrics(pred, target, noc=torch.tensor([[True, True, True, False, False]]))
    assert m["bad0.5"] == pytest.approx(3 / 5) and m["bad1"] == pytest.approx(3 / 5)
    assert m["bad2"] == pytest.approx(2 / 5) and m["bad4"] == pytest.approx(1 / 5)
    assert m["epe_noc"] == pytest.approx((0 + 0.4 + 1.5) / 3) and m["bad1_noc"] == pytest.approx(1 / 3)
    assert m["d1"] == pytest.approx(1 / 5)  # only the 10 px error is over 3 px and 5 %


def test_depth_metrics_known_answers():
    target = np.array([[10.0, 20.0], [40.0, 100.0]])  # 100 m lies beyond the 80 m cap: ignored
    pred = np.array([[11.0, 15.0], [40.0, 5.0]])
    m = metrics.depth_metrics(pred, target)
    assert m["rmse"] == pytest.approx(math.sqrt((1 + 25 + 0) / 3))
    assert m["rel"] == pytest.approx((0.1 + 0.25 + 0.0) / 3)
    assert m["log10"] == pytest.approx((math.log10(1.1) + abs(math.log10(0.75)) + 0.0) / 3)
    # ratios 1.1, 1.333, 1.0: two under 1.25, all three under 1.5625
    assert m["delta1"] == pytest.approx(2 / 3) and m["delta2"] == 1.0 and m["delta3"] == 1.0
    # per image, then averaged; an image without valid depth is skipped
    batch = metrics.depth_metrics(np.stack([pred, pred]), np.stack([target, np.zeros_like(target)]))
    assert batch["rmse"] == pytest.approx(m["rmse"])
    assert math.isnan(metrics.depth_metrics(pred, np.zeros_like(target))["rel"])


def test_band_meter_known_answers_and_its_sum_is_the_pooled_epe():
    target = np.array([[2.0, 6.0, 10.0, 14.0]])
    pred = np.array([[3.0, 5.0, 13.0, 14.5]])
    meter = metrics.BandMeter([0, 8, 16])
    meter.update(pred, target)
    low, high = meter.result()
    assert (low["share"], low["epe"], low["bias"]) == (0.5, 1.0, 0.0)  # +1 and -1
    assert (high["share"], high["epe"], high["bias"]) == (0.5, 1.75, 1.75)  # +3 and +0.5
    pooled = metrics.epe(pred, target, reduction="pooled")
    assert sum(b["share"] * b["epe"] for b in (low, high)) == pytest.approx(pooled)


def test_band_meter_leaves_out_pixels_outside_its_bands_and_invalid_ones():
    meter = metrics.BandMeter([0, 4])
    meter.update(np.array([[1.0, 9.0, 2.0]]), np.array([[1.5, 20.0, 3.0]]), np.array([[True, True, False]]))
    (band,) = meter.result()
    assert band["share"] == 1.0 and band["epe"] == 0.5 and band["bias"] == -0.5
    empty = metrics.BandMeter([0, 4, 8])
    assert all(math.isnan(b["epe"]) for b in empty.result())


@pytest.mark.parametrize("edges", [[8], [0, 8, 8], [8, 0], [-1, 4]])
def test_band_edges_must_rise_from_zero_up(edges):
    with pytest.raises(ValueError, match="band edges"):
        metrics.BandMeter(edges)
