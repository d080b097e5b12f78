"""Names and links from a hostile folder or model never make a command write outside its folder."""

import shutil

import pytest

from ragstereo.cli import main
from ragstereo.core.files import checked_name
from ragstereo.core.locks import FolderBusy, folder_lock
from ragstereo.inference.pretrained import shipped_base_model


@pytest.mark.parametrize("name", ["x/../../victim", "../up", ".hidden", "-flag", "a" * 65, "", "a b", "sl/ash"])
def test_unsafe_names_are_refused(name):
    with pytest.raises(ValueError, match="cannot name a file"):
        checked_name(name)


@pytest.mark.parametrize("name", ["cloudy", "night-rain_2", "KITTI.2015", "a+b"])
def test_plain_names_pass(name):
    assert checked_name(name) == name


def test_learn_refuses_a_scene_name_that_is_a_path(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["learn", "--model", str(tmp_path), "--frames", str(tmp_path), "--scene", "x/../../pwned",
              "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2 and "cannot name a file" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_the_lock_never_follows_a_planted_link(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / ".lock").symlink_to(victim)
    with pytest.raises(FolderBusy, match="symbolic link"):
        with folder_lock(folder):
            pass
    assert victim.read_text() == "keep me"


def _copied_base(tmp_path):
    model = tmp_path / "model"
    shutil.copytree(shipped_base_model(), model)
    return model


def test_export_into_a_model_folder_is_refused_and_the_model_kept(tmp_path, capsys):
    model = _copied_base(tmp_path)
    before = (model / "manifest.json").read_bytes()
    assert main(["export", "--model", str(model), "--out", str(model)]) == 2
    assert "not an ONNX export" in capsys.readouterr().err
    assert (model / "manifest.json").read_bytes() == before


def test_export_of_a_model_with_a_path_for_a_scene_name_is_refused(tmp_path, capsys, smoke_rag_run):
    from ragstereo.core.checkpoint import load_checkpoint, save_checkpoint

    manifest, tensors = load_checkpoint(smoke_rag_run / "model")
    manifest["model"]["scenes"][0] = "../../../pwned"  # saved as such, as someone else's model could be
    model = tmp_path / "model"
    save_checkpoint(model, tensors, {k: v for k, v in manifest.items() if k not in ("format_version",
                                                                                      "package_version", "weights")})
    out = tmp_path / "onnx"
    assert main(["export", "--model", str(model), "--out", str(out)]) == 2
    assert "cannot name a file" in capsys.readouterr().err
    assert not (tmp_path / "pwned.onnx").exists() and not out.exists()
