import torch

from ragstereo.tasks.losses import (photometric_error, self_supervised_loss, smoothness_loss, supervised_loss,
                              warp_right_to_left)


def _textured(h=16, w=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.nn.functional.avg_pool2d(torch.rand(1, 3, h + 2, w + 2, generator=g), 3, 1)


def test_supervised_loss_masks_invalid_and_out_of_range():
    target = torch.tensor([[[2.0, 0.0, 50.0, 4.0]]])
    valid = torch.tensor([[[True, True, True, False]]])
    pred = torch.tensor([[[2.5, 9.0, 0.0, 0.0]]])
    # only pixel 0 counts: 0 < d < maxdisp and valid; smooth L1 of 0.5 is 0.5 * 0.5^2
    assert torch.isclose(supervised_loss(pred, target, valid, maxdisp=24), torch.tensor(0.125))


def test_supervised_loss_without_labels_is_zero_not_nan():
    loss = supervised_loss(torch.ones(1, 2, 2, requires_grad=True), torch.zeros(1, 2, 2), torch.ones(1, 2, 2, dtype=torch.bool), 24)
    assert loss.item() == 0.0
    loss.backward()


def test_warp_of_a_known_shift_reconstructs_the_left_view():
    right = _textured()
    shift = 3
    left = torch.zeros_like(right)
    left[..., shift:] = right[..., :-shift]  # left(x) = right(x - d)
    recon, inside = warp_right_to_left(right, torch.full((1, 16, 32), float(shift)))
    assert torch.allclose(recon[..., shift:], left[..., shift:], atol=1e-5)
    assert not inside[..., :shift].any() and inside[..., shift:].all()


def test_photometric_loss_is_lowest_at_the_true_disparity():
    right = _textured(seed=1)
    left = torch.zeros_like(right)
    left[..., 4:] = right[..., :-4]
    losses = {d: float(self_supervised_loss(torch.full((1, 16, 32), float(d)), left, right)) for d in range(0, 9)}
    assert min(losses, key=losses.get) == 4


def test_photometric_error_is_zero_for_identical_images():
    img = _textured()
    assert float(photometric_error(img, img).max()) < 1e-6


def test_smoothness_is_zero_for_constant_disparity_and_edge_aware():
    img = _textured()
    assert float(smoothness_loss(torch.full((1, 16, 32), 5.0), img)) == 0.0
    step = torch.ones(1, 16, 32)
    step[..., 16:] = 2.0
    flat = torch.full_like(img, 0.5)
    edge = flat.clone()
    edge[..., 16:] = 1.0
    # a disparity edge costs less where the image has an edge too
    assert float(smoothness_loss(step, edge)) < float(smoothness_loss(step, flat))
