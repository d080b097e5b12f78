"""Names and links from a hostile folder or model never make a command write outside its folder."""

import shutil

import pytest
from PIL import Image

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
    assert "is a model folder; an export folder is not written into it" in capsys.readouterr().err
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
    from ragstereo.core.checkpoint import CheckpointError
    from ragstereo.inference.model import load_model

    with pytest.raises(CheckpointError, match="scene name '../../../pwned' cannot name a file"):
        load_model(model)  # refused where it enters: predict, stream, learn and export alike


def test_make_synthetic_never_deletes_a_file_it_did_not_write(tmp_path):
    from ragstereo.data.benchmarks import BENCHMARKS
    from ragstereo.data.synthetic import RenderSize, write_stream

    specs, size = BENCHMARKS["synthetic-weather"].synthetic, RenderSize(24, 48, 1, 1)
    root = write_stream(tmp_path, specs, size, frames=4, switch_every=2, progress=False, workers=1)
    (root / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="notes.txt"):
        write_stream(tmp_path, specs, size, frames=3, switch_every=1, progress=False, workers=1)
    assert (root / "notes.txt").read_text() == "mine" and len((root / "frames.txt").read_text().splitlines()) == 4
    (root / "notes.txt").unlink()  # its own earlier files alone (one frame more than now) are replaced
    write_stream(tmp_path, specs, size, frames=3, switch_every=1, progress=False, workers=1)
    assert len((root / "frames.txt").read_text().splitlines()) == 3 and not (root / "left" / "000003.png").exists()


def test_two_frames_of_one_name_are_refused(tmp_path):
    from ragstereo.data.records import LayoutError
    from ragstereo.inference.streaming import read_frames

    for side in ("left", "right"):
        (tmp_path / side).mkdir()
        for name in ("a.png", "a.jpg"):
            (tmp_path / side / name).write_bytes(b"")
    with pytest.raises(LayoutError, match="both write the outputs of frame 'a'"):
        read_frames(tmp_path)


def _folder_of(tmp_path, kind_file: str):
    folder = tmp_path / "theirs"
    folder.mkdir()
    (folder / kind_file).write_text("{}")
    (folder / "keep.txt").write_text("keep")
    return folder


@pytest.mark.parametrize("argv,kind_file,kind", [
    (["train", "--preset", "smoke", "--out"], "pretrain.json", "pretraining folder"),
    (["pretrain", "--preset", "smoke", "--steps", "1", "--out"], "learn.json", "learn folder"),
    (["report", "RUN", "RUN", "--out"], "pretrain.json", "pretraining folder"),
    (["compare", "--preset", "smoke", "--methods", "finetune", "--out"], "study.json", "study folder"),
    (["study", "ablation", "--preset", "smoke", "--out"], "comparison.json", "comparison folder"),
    (["run", "--preset", "smoke", "--out"], "frames.csv", "stream folder"),
])
def test_a_folder_of_another_command_is_refused_and_kept(tmp_path, capsys, argv, kind_file, kind):
    folder = _folder_of(tmp_path, kind_file)
    before = sorted(p.name for p in folder.iterdir())
    argv = [str(tmp_path) if a == "RUN" else a for a in argv]
    assert main(argv + [str(folder)]) == 2
    err = capsys.readouterr().err
    assert f"is a {kind}" in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in folder.iterdir()) == before and (folder / "keep.txt").read_text() == "keep"


def test_learn_and_train_into_a_model_folder_are_refused(tmp_path, capsys, smoke_rag_run):
    model = smoke_rag_run / "model"
    before = sorted(p.name for p in model.iterdir())
    assert main(["train", "--preset", "smoke", "--out", str(smoke_rag_run / "model"), "--overwrite"]) == 2
    assert "is a model folder" in capsys.readouterr().err
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
        Image.new("RGB", (8, 8)).save(tmp_path / side / "a.png")
    assert main(["learn", "--model", str(smoke_rag_run), "--frames", str(tmp_path), "--scene", "night",
                 "--out", str(model)]) == 2
    assert "is a model folder" in capsys.readouterr().err
    assert sorted(p.name for p in model.iterdir()) == before


def test_a_run_folder_is_claimed_and_refused_to_another_kind(tmp_path, capsys, smoke_rag_run):
    from ragstereo.core.locks import folder_kind

    assert folder_kind(smoke_rag_run) == "run folder"
    before = (smoke_rag_run / "last_row.png").read_bytes()
    assert main(["report", str(smoke_rag_run), str(smoke_rag_run), "--out", str(smoke_rag_run)]) == 2
    assert "is a run folder" in capsys.readouterr().err
    assert (smoke_rag_run / "last_row.png").read_bytes() == before


def test_compare_refuses_to_reuse_a_finished_run_of_another_seed(tmp_path, capsys, smoke_rag_run):
    shutil.copytree(smoke_rag_run, tmp_path / "cmp" / "rag")
    assert main(["compare", "--preset", "smoke", "--methods", "rag", "--seed", "7", "--out", str(tmp_path / "cmp"),
                 "--no-sgbm"]) == 2
    err = capsys.readouterr().err
    assert "other settings (seed)" in err
    assert not (tmp_path / "cmp" / "comparison.json").exists()


def _frames(tmp_path):
    for side in ("left", "right"):
        (tmp_path / "frames" / side).mkdir(parents=True, exist_ok=True)
        Image.new("RGB", (32, 32)).save(tmp_path / "frames" / side / "a.png")
    return tmp_path / "frames"


@pytest.mark.parametrize("argv", [
    ["run", "--preset", "smoke", "--out", "OUT"],
    ["compare", "--preset", "smoke", "--methods", "finetune", "--out", "OUT"],
    ["train", "--preset", "smoke", "--out", "OUT"],
    ["pretrain", "--preset", "smoke", "--steps", "1", "--out", "OUT"],
    ["study", "ablation", "--preset", "smoke", "--out", "OUT"],
    ["report", "RUN", "RUN", "--out", "OUT"],
    ["learn", "--model", "RUN", "--frames", "FRAMES", "--scene", "night", "--out", "OUT"],
    ["stream", "--model", "RUN", "--frames", "FRAMES", "--out", "OUT"],
    ["export", "--model", "RUN", "--out", "OUT"],
])
def test_every_writing_command_refuses_a_planted_link_in_its_folder(tmp_path, capsys, smoke_rag_run, argv):
    out = tmp_path / "out"
    out.mkdir()
    (out / ".ragstereo-folder").symlink_to(tmp_path / "planted-target")  # dangling: a write would create it
    names = {"OUT": str(out), "RUN": str(smoke_rag_run), "FRAMES": str(_frames(tmp_path))}
    assert main([names.get(a, a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert "symbolic link" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "planted-target").exists()
    assert sorted(p.name for p in out.iterdir()) == [".lock", ".ragstereo-folder"]
