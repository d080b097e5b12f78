"""The Python interface: ragstereo.load_model(...).predict(left, right) is the network's answer, polished."""

import numpy as np
import pytest
import torch

import ragstereo
from ragstereo.inference.model import load_model as load_checkpointed
from ragstereo.inference.polish import polish
from ragstereo.inference.pretrained import shipped_base_model


def test_predict_with_the_shipped_base_is_its_forward_pass():
    rng = np.random.default_rng(0)
    left, right = (rng.random((24, 36, 3)) * 255).astype(np.uint8), (rng.random((24, 36, 3)) * 255).astype(np.uint8)
    model = ragstereo.load_model("pretrained")
    assert model.scenes == ["pretrain"] and model.maxdisp == 36
    disparity = model.predict(left, right, polish=False)
    assert not model.last.polished
    net, _ = load_checkpointed(shipped_base_model())
    to_t = lambda im: torch.from_numpy(np.ascontiguousarray(im.transpose(2, 0, 1)).astype(np.float32) / 255)[None]
    with torch.no_grad():
        want = net(to_t(left), to_t(right))[0].numpy()
    assert disparity.shape == (24, 36) and np.abs(disparity - np.clip(want, 0, None)).max() < 1e-5
    # floats in [0, 1] and tensors are the same images
    assert np.array_equal(model.predict(left / 255.0, right / 255.0, polish=False), disparity)
    polished = model.predict(left, right)  # by default the answer is polished at the pair's size
    assert model.last.polished and polished.shape == disparity.shape and not np.array_equal(polished, disparity)
    assert np.array_equal(polished, polish(left, right, disparity))  # the network's answer, then the polish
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


def _dots_pair(disparity: int, height: int = 192, width: int = 384, block: int = 4):
    """Random blocks of dots; the right view is the left shifted by ``disparity`` px (one fronto-parallel plane)."""
    rng = np.random.default_rng(1)
    small = rng.random((height // block, (width + disparity) // block + 1, 3))
    texture = np.repeat(np.repeat(small, block, 0), block, 1)[:height]
    left = texture[:, :width]
    right = texture[:, disparity: disparity + width]  # right(x - d) = left(x)
    return (left * 255).astype(np.uint8), (right * 255).astype(np.uint8)


def test_predict_chooses_a_scale_that_holds_disparities_beyond_the_network_range():
    model = ragstereo.load_model("pretrained")
    left, right = _dots_pair(60)  # 60 px, beyond the shipped base's 36
    disparity = model.predict(left, right)
    assert model.last.chosen and model.last.scale < 0.6 and model.last.estimate > 0.85 * model.maxdisp
    inner = disparity[20:-20, 80:-20]  # away from the border the left view cannot see
    assert abs(float(np.median(inner)) - 60) < 6
    forced = model.predict(left, right, scale=1.0, polish=False)  # forced, the network answers at most its range
    assert not model.last.chosen and float(np.median(forced[20:-20, 80:-20])) < 37


def test_predict_enlarges_a_pair_whose_disparities_fill_little_of_the_range():
    from ragstereo.inference.tiling import MAX_UPSCALE, POLISHED_UPSCALE

    model = ragstereo.load_model("pretrained")
    left, right = _dots_pair(8, height=96, width=192)  # 8 px: under a quarter of the shipped base's 36
    disparity = model.predict(left, right, polish=False)
    assert model.last.chosen and model.last.scale == MAX_UPSCALE and model.last.estimate < 12
    assert model.last.size == (240, 480)  # what the network ran on
    assert abs(float(np.median(disparity[20:-20, 40:-20])) - 8) < 1  # answered at the input's size and px
    polished = model.predict(left, right)  # a polished answer is enlarged less
    assert model.last.chosen and model.last.scale == POLISHED_UPSCALE < MAX_UPSCALE and model.last.size == (144, 288)
    assert abs(float(np.median(polished[20:-20, 40:-20])) - 8) < 0.5


def test_predict_keeps_about_scale_1_where_the_range_is_filled():
    model = ragstereo.load_model("pretrained")
    left, right = _dots_pair(30)
    disparity = model.predict(left, right)
    assert model.last.chosen and 0.9 < model.last.scale < 1.15 and abs(float(np.median(disparity[20:-20, 60:-20])) - 30) < 2


def test_run_is_the_function_the_command_line_calls(tmp_path, smoke_rag_run):
    import json
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(smoke_rag_run, copy)
    results = ragstereo.run("rag", preset="smoke", out=copy, device="cpu", progress=False)  # finished: nothing learned
    saved = json.loads((smoke_rag_run / "results.json").read_text())
    np.testing.assert_array_equal(np.array(results.epe, float), np.array(saved["epe"], float))  # NaN above the diagonal
    assert (results.fae.epe, results.fae.d1) == (saved["fae"]["epe"], saved["fae"]["d1"]) and results.method == "rag"
    with pytest.raises(ValueError, match="other settings"):  # a finished run is resumed only as it was run
        ragstereo.run("rag", preset="smoke", out=copy, steps=7, device="cpu", progress=False)
    with pytest.raises(ValueError, match="supervision must be self or supervised"):
        ragstereo.learn(copy, tmp_path, "night", tmp_path / "learned", supervision="labels")


def test_refine_adapts_to_the_polished_answer_unless_the_polish_is_off(monkeypatch):
    from ragstereo.inference import api

    model = ragstereo.load_model("pretrained")
    left, right = _dots_pair(12, height=48, width=96)
    targets, polished = [], []
    real, real_polish = api.polished_target, api.polish_disparity
    monkeypatch.setattr(api, "polished_target", lambda *a: targets.append(real(*a)) or targets[-1])
    monkeypatch.setattr(api, "polish_disparity", lambda *a, **k: polished.append((real_polish(*a, **k), k)) or polished[-1][0])
    before = {k: v.clone() for k, v in model.network.state_dict().items()}
    answer = model.predict(left, right, scale=1.0, refine=2)
    disparity, mask = targets[0]
    (taught, _), (_, last) = polished  # the answer the network was taught competes in the last polish
    assert len(last["candidates"]) == 1 and last["candidates"][0] is taught
    assert disparity.shape == mask.shape == (1, 48, 96) and mask.float().mean() > 0.5  # SGBM agrees on most dots
    assert abs(float(np.median(answer[8:-8, 24:-8])) - 12) < 1
    model.predict(left, right, scale=1.0, refine=2, polish=False)  # the photometric loss: no target
    assert len(targets) == 1
    assert all(torch.equal(v, model.network.state_dict()[k]) for k, v in before.items())  # the weights as loaded
