import torch

from ragstereo.data.transforms import color_augment, random_crop, resize_disparity


def _sample():
    g = torch.Generator().manual_seed(0)
    left = torch.rand(3, 10, 16, generator=g)
    return {"left": left, "right": left.clone(), "disparity": torch.rand(10, 16, generator=g) * 5 + 1,
            "valid": torch.rand(10, 16, generator=g) > 0.3}


def test_resize_disparity_downsampling_ignores_invalid_pixels():
    d = torch.tensor([[4.0, 0.0, 8.0, 8.0], [4.0, 0.0, 8.0, 8.0]])
    valid = d > 0
    out, out_valid = resize_disparity(d, valid, (1, 2))
    # left cell: only the 4s are valid -> 4 (not 2), scaled by 2 / 4; right cell: 8 * 0.5
    assert out_valid.tolist() == [[True, True]]
    assert out.tolist() == [[2.0, 4.0]]


def test_resize_disparity_mostly_invalid_cell_is_invalid():
    d = torch.tensor([[4.0, 0.0, 0.0, 0.0]])
    _, out_valid = resize_disparity(d, d > 0, (1, 1))
    assert out_valid.tolist() == [[False]]


def test_crop_is_shared_by_both_views_and_labels():
    s = _sample()
    out = random_crop(s, (6, 8), torch.Generator().manual_seed(3))
    assert out["left"].shape == (3, 6, 8) and out["disparity"].shape == (6, 8)
    assert torch.equal(out["left"], out["right"])
    # find the window back in the source
    found = [(y, x) for y in range(5) for x in range(9) if torch.equal(s["left"][:, y:y + 6, x:x + 8], out["left"])]
    (y, x), = found
    assert torch.equal(out["disparity"], s["disparity"][y:y + 6, x:x + 8])


def test_colour_augmentation_is_identical_for_both_views_and_keeps_labels():
    s = _sample()
    out = color_augment(s, torch.Generator().manual_seed(1))
    assert torch.equal(out["left"], out["right"])
    assert not torch.equal(out["left"], s["left"])
    assert torch.equal(out["disparity"], s["disparity"])
    assert out["left"].min() >= 0 and out["left"].max() <= 1
