"""The Python interface: ragstereo.load_model(...).predict(left, right) is the network's answer."""

import numpy as np
import pytest
import torch

import ragstereo
from ragstereo.models import load_model as load_checkpointed, shipped_base_model


def test_predict_with_the_shipped_base_is_its_forward_pass():
    rng = np.random.default_rng(0)
    left, right = (rng.random((24, 36, 3)) * 255).astype(np.uint8), (rng.random((24, 36, 3)) * 255).astype(np.uint8)
    model = ragstereo.load_model("pretrained")
    assert model.scenes == ["pretrain"] and model.maxdisp == 36
    disparity = model.predict(left, right)
    net, _ = load_checkpointed(shipped_base_model())
    to_t = lambda im: torch.from_numpy(np.ascontiguousarray(im.transpose(2, 0, 1)).astype(np.float32) / 255)[None]
    with torch.no_grad():
        want = net(to_t(left), to_t(right))[0].numpy()
    assert disparity.shape == (24, 36) and np.abs(disparity - np.clip(want, 0, None)).max() < 1e-5
    # floats in [0, 1] and tensors are the same images
    assert np.array_equal(model.predict(left / 255.0, right / 255.0), disparity)
    assert model.last.size == (24, 36) and model.last.strip_rows is None
    assert model.route(left) == "pretrain"  # no router: the one path


def test_predict_refuses_what_is_not_a_pair():
    model = ragstereo.load_model("pretrained")
    with pytest.raises(ValueError, match="both views"):
        model.predict(np.zeros((12, 12, 3)))
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        model.predict(np.zeros((12, 12)), np.zeros((12, 12)))
    with pytest.raises(ValueError, match="differ"):
        model.predict(np.zeros((12, 12, 3)), np.zeros((12, 24, 3)))
