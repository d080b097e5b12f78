import json

import pytest
import torch

from ragstereo.core import checkpoint
from ragstereo.core.checkpoint import CheckpointError
from ragstereo.inference.model import load_model, save_stereonet
from ragstereo.nn.genotype import Genotype
from ragstereo.nn.network import NetConfig, StereoNet

CFG = NetConfig(maxdisp=24, feature_width=2, matching_width=2)
GENO = Genotype(feature=(((1, "skip"), (0, "conv")), ((2, "conv"), (0, "skip")), ((3, "conv"), (1, "conv"))),
                matching=(((0, "conv"), (1, "skip")), ((2, "conv"), (1, "conv")), ((0, "skip"), (3, "conv"))))


def _trained_net():
    torch.manual_seed(0)
    net = StereoNet(CFG, GENO)
    net.train()
    with torch.no_grad():  # move BatchNorm statistics away from their initial values
        net(torch.rand(2, 3, 24, 48), torch.rand(2, 3, 24, 48))
    return net.eval()


def test_round_trip_is_bit_identical(tmp_path):
    net = _trained_net()
    save_stereonet(tmp_path / "model", net)
    loaded, manifest = load_model(tmp_path / "model")
    assert manifest["model"]["genotype"] == GENO.to_dict()
    left, right = torch.rand(1, 3, 30, 50), torch.rand(1, 3, 30, 50)
    with torch.no_grad():
        assert torch.equal(net(left, right), loaded(left, right))


def test_crash_mid_save_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    net = _trained_net()
    save_stereonet(tmp_path / "m", net)
    before = (tmp_path / "m" / "manifest.json").read_text()

    def explode(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(checkpoint, "save_file", explode)
    with pytest.raises(OSError):
        save_stereonet(tmp_path / "m", StereoNet(CFG))
    assert (tmp_path / "m" / "manifest.json").read_text() == before
    loaded, _ = load_model(tmp_path / "m")
    x = torch.rand(1, 3, 24, 24)
    with torch.no_grad():
        assert torch.equal(loaded(x, x), net(x, x))
    assert sorted(p.name for p in (tmp_path / "m").iterdir() if p.name.startswith(".")) == []


def test_resave_removes_stale_weights(tmp_path):
    save_stereonet(tmp_path / "m", _trained_net())
    save_stereonet(tmp_path / "m", StereoNet(CFG))
    assert len(list((tmp_path / "m").glob("weights-*.safetensors"))) == 1


def test_bad_checkpoints(tmp_path):
    with pytest.raises(CheckpointError, match="no manifest.json"):
        load_model(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="corrupt manifest"):
        load_model(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"format_version": 99}))
    with pytest.raises(CheckpointError, match="format"):
        load_model(tmp_path)
    save_stereonet(tmp_path / "ok", _trained_net())
    for w in (tmp_path / "ok").glob("weights-*"):
        w.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="unreadable"):
        load_model(tmp_path / "ok")


@pytest.mark.parametrize("weights", ["../outside.safetensors", "/etc/passwd", "", None, ["a"], "sub/w.safetensors"])
def test_the_weights_entry_names_a_file_in_the_folder_only(tmp_path, weights):
    save_stereonet(tmp_path / "m", _trained_net())
    manifest = json.loads((tmp_path / "m" / "manifest.json").read_text())
    (tmp_path / "outside.safetensors").write_bytes((next((tmp_path / "m").glob("weights-*"))).read_bytes())
    manifest["weights"] = weights
    (tmp_path / "m" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="not a file name in the folder"):
        load_model(tmp_path / "m")


def test_weights_linked_from_outside_the_folder_are_refused(tmp_path):
    save_stereonet(tmp_path / "m", _trained_net())
    (weights,) = (tmp_path / "m").glob("weights-*")
    outside = tmp_path / "elsewhere.safetensors"
    weights.rename(outside)
    weights.symlink_to(outside)
    with pytest.raises(CheckpointError, match="links outside"):
        load_model(tmp_path / "m")


@pytest.mark.parametrize("text", ["[1, 2]", "null", "\"text\"", "7"])
def test_a_manifest_that_is_not_an_object_is_corrupt(tmp_path, text):
    (tmp_path / "manifest.json").write_text(text)
    with pytest.raises(CheckpointError, match="corrupt manifest"):
        load_model(tmp_path)


def test_a_manifest_that_does_not_fit_its_weights_is_one_short_error(tmp_path, strip_digest):
    save_stereonet(tmp_path / "m", _trained_net())
    strip_digest(tmp_path / "m")  # the shape checks behind the digest's
    manifest = json.loads((tmp_path / "m" / "manifest.json").read_text())
    manifest["model"]["config"]["matching_width"] = 6  # other tensor shapes than the saved ones
    (tmp_path / "m" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError) as info:
        load_model(tmp_path / "m")
    assert str(tmp_path / "m") in str(info.value) and len(str(info.value)) < 600
    manifest["model"]["config"] = None
    (tmp_path / "m" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="malformed|does not match"):
        load_model(tmp_path / "m")


def test_an_edited_model_section_is_refused_even_where_the_shapes_still_fit(tmp_path):
    save_stereonet(tmp_path / "m", _trained_net())
    load_model(tmp_path / "m")  # as saved: fine
    path = tmp_path / "m" / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["model"]["config"]["maxdisp"] = 48  # same tensor shapes, other disparities
    path.write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="edited after saving"):
        load_model(tmp_path / "m")
    manifest["model"]["config"]["maxdisp"] = 24
    manifest["note"] = "fields outside the model section may change"
    path.write_text(json.dumps(manifest, indent=4))
    load_model(tmp_path / "m")


def test_saved_files_take_the_umask_mode_and_a_failed_manifest_leaves_no_temporary(tmp_path, monkeypatch):
    import os

    old = os.umask(0o022)
    try:
        save_stereonet(tmp_path / "m", _trained_net())
        for name in ("manifest.json", next((tmp_path / "m").glob("weights-*")).name):
            assert (tmp_path / "m" / name).stat().st_mode & 0o777 == 0o644
    finally:
        os.umask(old)

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(checkpoint.json, "dump", full_disk)
    with pytest.raises(OSError):
        save_stereonet(tmp_path / "m", StereoNet(CFG))
    assert [p.name for p in (tmp_path / "m").iterdir() if p.name.startswith(".")] == []
    load_model(tmp_path / "m")  # the previous checkpoint is intact
