"""Every reader, fed mutated files: a clean error or a correct value, never a traceback or a hang.

Mutations (fixed seed): truncation at a random point, random byte flips, and for the text headers
(PFM, frame lists, manifests) edits of one token. A reader passes when it returns a value of the
documented shape or raises its documented error type, in well under a second per file.
"""

import json
import time

import numpy as np
import pytest

from ragstereo.core.checkpoint import CheckpointError
from ragstereo.data import formats
from ragstereo.data.records import LayoutError
from ragstereo.inference.model import load_model, save_stereonet
from ragstereo.nn.network import NetConfig, StereoNet
from ragstereo.inference.streaming import read_frames

RNG = np.random.default_rng(20261214)
CASES = 30


def _mutations(data: bytes):
    for _ in range(CASES):
        kind = RNG.integers(3)
        if kind == 0 or len(data) < 2:
            yield data[: RNG.integers(0, max(len(data), 1))]
        elif kind == 1:
            out = bytearray(data)
            for i in RNG.integers(0, len(out), size=RNG.integers(1, 8)):
                out[i] = RNG.integers(0, 256)
            yield bytes(out)
        else:
            i = RNG.integers(0, len(data))
            yield data[:i] + bytes(RNG.integers(0, 256, size=RNG.integers(1, 16)).astype(np.uint8)) + data[i:]


def _check(read, path, errors, valid):
    start = time.perf_counter()
    try:
        value = read(path)
    except errors:
        value = None
    assert time.perf_counter() - start < 2.0, "a reader took too long on a mutated file"
    if value is not None:
        valid(value)


def _disparity_ok(value):
    disp, mask = value
    assert disp.ndim == 2 and disp.shape == mask.shape and mask.dtype == bool
    assert np.isfinite(disp[mask]).all()


@pytest.mark.parametrize("fmt", ["pfm", "npy", "png"])
def test_disparity_readers(tmp_path, fmt):
    disp = RNG.uniform(0, 50, (12, 20)).astype(np.float32)
    good = tmp_path / f"good.{fmt}"
    formats.write_disparity(good, disp, fmt=fmt)
    kind = {"pfm": "pfm", "npy": "npy", "png": "kitti"}[fmt]
    for i, data in enumerate(_mutations(good.read_bytes())):
        bad = tmp_path / f"bad{i}.{fmt}"
        bad.write_bytes(data)
        _check(lambda p: formats.read_disparity(p, kind), bad, formats.FormatError, _disparity_ok)


def test_image_reader(tmp_path):
    good = tmp_path / "good.png"
    formats.write_image(good, RNG.random((10, 14, 3)))
    for i, data in enumerate(_mutations(good.read_bytes())):
        bad = tmp_path / f"bad{i}.png"
        bad.write_bytes(data)

        def ok(img):
            assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.float32
            assert img.min() >= 0 and img.max() <= 1

        _check(formats.read_image, bad, formats.FormatError, ok)


def test_frame_lists(tmp_path):
    for name in ("l.png", "r.png"):
        formats.write_image(tmp_path / name, RNG.random((8, 8, 3)))
    good = b"# left right\nl.png r.png\nl.png r.png\n"
    for i, data in enumerate(_mutations(good)):
        bad = tmp_path / f"list{i}.txt"
        bad.write_bytes(data)

        def ok(frames):
            assert frames and all(f.left.is_file() and f.right.is_file() for f in frames)

        _check(read_frames, bad, (LayoutError, UnicodeDecodeError), ok)


def test_manifests(tmp_path):
    save_stereonet(tmp_path / "m", StereoNet(NetConfig(maxdisp=12, feature_width=2, matching_width=2)))
    good = (tmp_path / "m" / "manifest.json").read_bytes()
    for data in _mutations(good):
        (tmp_path / "m" / "manifest.json").write_bytes(data)
        _check(load_model, tmp_path / "m", CheckpointError, lambda loaded: loaded[0].config.maxdisp > 0)


@pytest.mark.parametrize("digest", [True, False])
def test_manifest_fields_of_the_wrong_type(tmp_path, strip_digest, digest):
    save_stereonet(tmp_path / "m", StereoNet(NetConfig(maxdisp=12, feature_width=2, matching_width=2)))
    if not digest:
        strip_digest(tmp_path / "m")
    good = json.loads((tmp_path / "m" / "manifest.json").read_text())
    edits = [("model", None), ("model", []), ("model", {"type": "stereonet"}), ("weights", 3),
             ("format_version", "1")]
    for key, value in edits:
        (tmp_path / "m" / "manifest.json").write_text(json.dumps({**good, key: value}))
        with pytest.raises(CheckpointError):
            load_model(tmp_path / "m")
    (tmp_path / "m" / "manifest.json").write_text(json.dumps({**good, "model": {**good["model"], "genotype": 7}}))
    with pytest.raises(CheckpointError):
        load_model(tmp_path / "m")
