"""Colour transfer: L*a*b* conversion and the transfer on images of known statistics."""

import pytest
import torch

from ragstereo.data.colour import ColourStats, StatsAccumulator, lab_to_rgb, rgb_to_lab, transfer_pair


def test_lab_known_values_and_round_trip():
    white, black = torch.ones(1, 3, 1, 1), torch.zeros(1, 3, 1, 1)
    assert torch.allclose(rgb_to_lab(white)[0, :, 0, 0], torch.tensor([100.0, 0.0, 0.0]), atol=1e-2)
    assert torch.allclose(rgb_to_lab(black)[0, :, 0, 0], torch.zeros(3), atol=1e-3)
    red = rgb_to_lab(torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1))[0, :, 0, 0]
    assert torch.allclose(red, torch.tensor([53.24, 80.09, 67.20]), atol=0.05)  # sRGB red in L*a*b* (D65)
    x = torch.rand(2, 3, 8, 8)
    assert torch.allclose(lab_to_rgb(rgb_to_lab(x)), x, atol=1e-4)


def _image_with_stats(mean, std, seed, size=(2, 3, 16, 24)):
    g = torch.Generator().manual_seed(seed)
    z = torch.randn(size, generator=g)
    z = (z - z.mean((0, 2, 3), keepdim=True)) / z.std((0, 2, 3), unbiased=False, keepdim=True)
    return lab_to_rgb(z * torch.tensor(std).view(1, 3, 1, 1) + torch.tensor(mean).view(1, 3, 1, 1))


def test_transfer_gives_the_target_statistics_to_both_views():
    left = _image_with_stats([50.0, 5.0, -5.0], [8.0, 3.0, 3.0], seed=0)
    right = _image_with_stats([55.0, 4.0, -3.0], [7.0, 3.0, 2.0], seed=1)
    target = ColourStats(torch.tensor([40.0, -4.0, 10.0]), torch.tensor([5.0, 2.0, 4.0]))
    new_left, new_right = transfer_pair(left, right, target)
    for i in range(2):  # per pair: the two views together carry the target's statistics
        acc = StatsAccumulator()
        acc.add(torch.stack([new_left[i], new_right[i]]))
        got = acc.result()
        assert torch.allclose(got.mean, target.mean, atol=0.3), got
        assert torch.allclose(got.std, target.std, rtol=0.05, atol=0.1), got
    # one mapping per pair: a pixel equal in both views stays equal
    same = left.clone()
    a, b = transfer_pair(same, same, target)
    assert torch.allclose(a, b)


def test_accumulated_statistics_equal_the_direct_ones():
    images = torch.rand(4, 3, 10, 12)
    acc = StatsAccumulator()
    acc.add(images[:1])
    acc.add(images[1:])
    lab = rgb_to_lab(images).transpose(0, 1).flatten(1).double()
    stats = acc.result()
    assert torch.allclose(stats.mean.double(), lab.mean(1), atol=1e-4)
    assert torch.allclose(stats.std.double(), lab.std(1, unbiased=False), atol=1e-4)
    with pytest.raises(ValueError):
        StatsAccumulator().result()
