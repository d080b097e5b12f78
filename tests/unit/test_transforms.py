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



def test_training_batches_keep_the_order_of_a_shuffled_loader():
    """The rank-aware batch stream equals DataLoader(shuffle=True, generator=seed) in one process."""
    import itertools

    import torch
    from torch.utils.data import DataLoader

    from ragstereo.data.benchmarks import load_benchmark
    from ragstereo.data.dataset import SceneDataset
    from ragstereo.continual.presets import get_preset
    from ragstereo.train.trainer import batch_stream, collate, make_transform

    records = load_benchmark("synthetic-weather", preset="smoke", progress=False)[0].train
    config = get_preset("smoke").train
    got = [b["name"] for b in itertools.islice(batch_stream(records, config, 5, True), 6)]
    dataset = SceneDataset(records, make_transform(config), seed=5)
    generator, want = torch.Generator().manual_seed(5), []
    for epoch in range(2):
        dataset.set_epoch(epoch)
        want += [b["name"] for b in DataLoader(dataset, batch_size=2, shuffle=True, drop_last=True,
                                               generator=generator, collate_fn=collate)]
    assert got == want[:6]
