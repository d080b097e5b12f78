"""Random-dot re-texturing: the right view's disparities, and views that only matching explains."""

import torch

from ragstereo.data.retexture import random_texture, retexture, right_view_disparity
from ragstereo.train.trainer import TrainConfig, make_transform


def two_planes(h=6, w=80):
    """A far plane at 5 px and a near box at 12 px over left columns 40-59."""
    disp = torch.full((h, w), 5.0)
    disp[:, 40:60] = 12.0
    return disp, torch.ones(h, w, dtype=torch.bool)


def test_right_view_disparity_of_a_box_before_a_wall():
    disp_right, seen = right_view_disparity(*two_planes())
    row, known = disp_right[0], seen[0]
    assert torch.all(row[:28] == 5) and torch.all(row[28:48] == 12)  # the box hides the wall behind it
    assert not known[48:55].any()          # wall the left view cannot see (behind the box)
    assert torch.all(row[55:75] == 5) and not known[75:].any()  # beyond the left view's border


def test_right_view_disparity_of_a_slanted_plane_is_exact():
    w = 80
    disp = (3 + 0.1 * torch.arange(w, dtype=torch.float32)).expand(4, w).clone()
    disp_right, seen = right_view_disparity(disp, torch.ones(4, w, dtype=torch.bool))
    xr = torch.arange(w, dtype=torch.float32)
    expected = 3 + 0.1 * (xr + 3) / 0.9  # x - d(x) = xr
    assert seen[0, :60].all() and not seen[0, 70:].any()
    torch.testing.assert_close(disp_right[seen], expected.expand(4, w)[seen], atol=1e-4, rtol=0)


def test_invalid_left_pixels_land_nowhere():
    disp, valid = two_planes()
    valid[:, 40:60] = False
    _, seen = right_view_disparity(disp, valid)
    assert seen[0, :35].all() and seen[0, 55:75].all()  # the wall on both sides
    assert not seen[0, 35:55].any()  # where only the unknown box could land


def test_retextured_views_match_exactly_where_both_see():
    disp, valid = two_planes()
    sample = {"left": torch.zeros(3, 6, 80), "right": torch.zeros(3, 6, 80), "disparity": disp, "valid": valid,
              "name": "pair"}
    out = retexture(sample, torch.Generator().manual_seed(0))
    assert out["disparity"] is disp and out["name"] == "pair"
    left, right = out["left"], out["right"]
    assert left.std() > 0.05 and 0 <= float(right.min()) and float(right.max()) <= 1
    torch.testing.assert_close(right[:, :, :28], left[:, :, 5:33], atol=1e-5, rtol=0)   # the wall
    torch.testing.assert_close(right[:, :, 28:48], left[:, :, 40:60], atol=1e-5, rtol=0)  # the box
    assert (right[:, :, 48:55] - left[:, :, 53:60]).abs().mean() > 0.05  # occluded: independent noise


def test_random_texture_is_noise_in_the_unit_range_blurred_then_stretched_back():
    dots = random_texture(30, 30, 0.0, torch.Generator().manual_seed(0))
    blobs = random_texture(30, 30, 1.5, torch.Generator().manual_seed(0))
    assert dots.shape == blobs.shape == (3, 30, 30)
    assert 0 <= float(dots.amin()) < 0.01 and 0.99 < float(dots.amax()) < 1
    torch.testing.assert_close(blobs.amin((1, 2)), torch.zeros(3))
    torch.testing.assert_close(blobs.amax((1, 2)), torch.ones(3))
    neighbours = lambda im: float((im[:, :, 1:] - im[:, :, :-1]).abs().mean())
    assert neighbours(blobs) < neighbours(dots) / 3  # blurred: neighbours alike


def test_the_training_transform_retextures_the_share_it_is_given():
    disp, valid = two_planes(24, 80)
    sample = {"left": torch.rand(3, 24, 80), "right": torch.rand(3, 24, 80), "disparity": disp, "valid": valid}
    off, on = (make_transform(TrainConfig(crop=(16, 64), augment=False, retexture=r)) for r in (0.0, 1.0))
    plain = off(sample, torch.Generator().manual_seed(3))
    dots = on(sample, torch.Generator().manual_seed(3))
    # off: the crop of the images as they are (no draw spent on the share)
    y, x = next((y, x) for y in range(9) for x in range(17)
                if torch.equal(plain["left"], sample["left"][:, y:y + 16, x:x + 64]))
    assert torch.equal(plain["disparity"], disp[y:y + 16, x:x + 64])
    assert dots["left"].shape == (3, 16, 64)
    assert not any(torch.equal(dots["left"], sample["left"][:, a:a + 16, b:b + 64]) for a in range(9) for b in range(17))
    unlabelled = {k: sample[k] for k in ("left", "right")}
    assert on(unlabelled, torch.Generator().manual_seed(3))["left"].shape == (3, 16, 64)  # nothing to re-texture
