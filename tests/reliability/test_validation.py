"""Every input is checked before work starts: config values, option ranges, the environment, cameras,
and answers that are not finite. Each case ends in one line and exit 2, nothing written."""

import json
from dataclasses import asdict

import numpy as np
import pytest
import yaml

from ragstereo.cli import main
from ragstereo.continual.presets import PRESETS, preset_from_dict
from ragstereo.core.launch import launch_environment
from ragstereo.inference.geometry import StereoCamera
from ragstereo.inference.sgbm import check_block
from ragstereo.inference.tiling import finite_answer


def _settings(**changes) -> dict:
    data = json.loads(json.dumps(asdict(PRESETS["smoke"])))
    for dotted, value in changes.items():
        section, key = dotted.split("__")
        data[section][key] = value
    return data


def test_every_preset_round_trips_through_the_checked_settings():
    for preset in PRESETS.values():
        assert preset_from_dict(json.loads(json.dumps(asdict(preset)))) == preset


@pytest.mark.parametrize("change,message", [
    ({"train__steps": "many"}, "settings.train.steps must be a whole number"),
    ({"train__steps": 1.5}, "settings.train.steps must be a whole number"),
    ({"train__steps": -5}, "settings.train.steps must be a whole number"),
    ({"train__steps": 10 ** 12}, "settings.train.steps must be a whole number"),
    ({"train__crop": "72x144"}, "settings.train.crop must be a list of 2"),
    ({"train__crop": [72]}, "settings.train.crop must be a list of 2"),
    ({"train__lr": float("nan")}, "settings.train.lr must be a finite number"),
    ({"train__augment": 1}, "settings.train.augment must be true or false"),
    ({"router__steps": -1}, "settings.router.steps must be a whole number"),
    ({"search__max_skip": "two"}, "settings.search.max_skip must be a whole number"),
])
def test_bad_setting_values_are_refused_by_name(change, message):
    with pytest.raises(ValueError, match=message.replace(".", r"\.")):
        preset_from_dict(_settings(**change))


@pytest.mark.parametrize("config,message", [
    ({"seed": "zero"}, "seed must be a whole number"),
    ({"seed": True}, "seed must be a whole number"),
    ({"settings": _settings(train__steps=-5)}, "settings.train.steps must be a whole number"),
    ({"scenes": [1, 2]}, "scenes must be a list of scene names"),
])
def test_run_refuses_a_bad_config_before_anything_is_written(tmp_path, capsys, config, message):
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump({"command": "run", "preset": "smoke", **config}))
    assert main(["run", "--config", str(path), "--out", str(tmp_path / "run"), "--device", "cpu"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("argv", [
    ["sgbm", "--block", "4"], ["sgbm", "--block", "0"], ["sgbm", "--block", "-1"], ["sgbm", "--block", "999"],
    ["run", "--preset", "smoke", "--steps", str(10 ** 12)],
    ["predict", "--left", "l.png", "--right", "r.png", "--out", "d.png", "--scale", "1e-9"],
    ["predict", "--left", "l.png", "--right", "r.png", "--out", "d.png", "--refine", "1", "--refine-lr", "1e9"],
])
def test_out_of_range_options_are_refused(tmp_path, monkeypatch, capsys, argv):
    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)  # refused by the command itself
    except SystemExit as exit_info:  # refused by the option's type
        code = exit_info.code
    err = capsys.readouterr().err
    assert code == 2 and ("expected" in err or "odd, from 1 to 51" in err), err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("block", [4, 0, -1, 53, 999, 5.0, True])
def test_sgbm_refuses_a_block_it_cannot_use(block):
    with pytest.raises(ValueError, match="odd, from 1 to 51"):
        check_block(block)


@pytest.mark.parametrize("env,message", [
    ({"RANK": "abc"}, "RANK='abc' in the environment is not a whole number"),
    ({"WORLD_SIZE": "two"}, "WORLD_SIZE='two'"),
    ({"RANK": "3", "WORLD_SIZE": "2"}, "do not describe a launch"),
    ({"WORLD_SIZE": "0"}, "do not describe a launch"),
])
def test_a_garbled_launch_environment_is_a_clear_error(monkeypatch, env, message):
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    with pytest.raises(ValueError, match=message):
        launch_environment()


def test_a_training_command_names_the_garbled_variable(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("RANK", "abc")
    assert main(["run", "--preset", "smoke", "--out", str(tmp_path / "run"), "--device", "cpu"]) == 2
    assert "RANK='abc'" in capsys.readouterr().err and not (tmp_path / "run").exists()


def test_predict_runs_in_one_process_and_speaks_whatever_the_environment_says(tmp_path, monkeypatch, capsys):
    from ragstereo.data import formats

    rng = np.random.default_rng(0)
    image = rng.random((48, 96, 3)).astype(np.float32)
    formats.write_image(tmp_path / "l.png", image)
    formats.write_image(tmp_path / "r.png", np.roll(image, -4, axis=1))
    for name, value in {"WORLD_SIZE": "2", "RANK": "1", "MASTER_ADDR": "10.255.255.1", "MASTER_PORT": "1"}.items():
        monkeypatch.setenv(name, value)  # a leftover of another launch: joining it would wait for ever
    assert main(["predict", "--left", str(tmp_path / "l.png"), "--right", str(tmp_path / "r.png"),
                 "--out", str(tmp_path / "d.png")]) == 0
    assert (tmp_path / "d.png").is_file() and "d.png" in capsys.readouterr().out


@pytest.mark.parametrize("camera,message", [
    (dict(focal=1e300, baseline=1e300), "too large for a depth in float32"),
    (dict(focal=700, baseline=0.5, doffs=float("inf")), "doffs must be a finite number"),
    (dict(focal=700, baseline=0.5, cx=float("nan")), "cx must be a finite number"),
    (dict(focal=float("inf"), baseline=0.5), "focal must be a positive number"),
    (dict(focal=700, baseline=-1), "baseline must be a positive number"),
])
def test_camera_values_are_finite_and_positive(camera, message):
    with pytest.raises(ValueError, match=message):
        StereoCamera(**camera)


def test_an_answer_that_is_not_finite_is_an_error():
    answer = np.ones((4, 4), np.float32)
    assert finite_answer(answer) is answer
    answer[1, 2] = np.nan
    with pytest.raises(ValueError, match="NaN or infinite values on 1 pixels .the refine-lr too large"):
        finite_answer(answer, "refine_lr")


def test_an_adapted_model_that_is_not_finite_is_not_saved(tmp_path):
    import shutil

    import torch

    from ragstereo.inference.adaptation import save_adapted
    from ragstereo.inference.model import load_model
    from ragstereo.inference.pretrained import shipped_base_model

    source = tmp_path / "model"
    shutil.copytree(shipped_base_model(), source)
    model, _ = load_model(source, torch.device("cpu"))
    with torch.no_grad():
        next(model.net.parameters()).fill_(float("nan"))
    with pytest.raises(ValueError, match="not finite"):
        save_adapted(source, model, tmp_path / "adapted", {"mode": "full"})
    assert not (tmp_path / "adapted").exists()


@pytest.mark.parametrize("size", [(1, 1), (8, 8), (15, 64)])
def test_a_pair_too_small_to_match_is_refused(size):
    from ragstereo import load_model

    image = np.zeros(size + (3,), np.float32)
    with pytest.raises(ValueError, match="too small to match"):
        load_model("pretrained").predict(image, image)


def test_an_image_too_large_is_refused_from_its_header(tmp_path):
    from PIL import Image

    from ragstereo.data import formats

    Image.new("RGB", (400, 300)).save(tmp_path / "big.png")
    with pytest.raises(formats.FormatError, match="400 x 300 = 120,000 pixels, more than --max-pixels 100000"):
        formats.read_image(tmp_path / "big.png", max_pixels=100_000)
    assert formats.read_image(tmp_path / "big.png", max_pixels=120_000).shape == (300, 400, 3)


def test_a_full_disk_while_saving_weights_is_an_os_error(tmp_path, monkeypatch):
    import torch
    from safetensors import SafetensorError

    from ragstereo.core import checkpoint

    def full(*args, **kwargs):
        raise SafetensorError("Error while serializing: No space left on device (os error 28)")

    monkeypatch.setattr(checkpoint, "save_file", full)
    with pytest.raises(OSError, match="the weights could not be written .*No space left"):
        checkpoint.save_checkpoint(tmp_path / "model", {"w": torch.zeros(2)}, {"model": {}})
    assert list((tmp_path / "model").iterdir()) == []


def test_staged_folders_get_the_umask_mode(tmp_path):
    import os

    from ragstereo.data.formats import staged_directory

    old = os.umask(0o022)
    try:
        with staged_directory(tmp_path / "out") as tmp:
            (tmp / "a.txt").write_text("a")
    finally:
        os.umask(old)
    assert (tmp_path / "out").stat().st_mode & 0o777 == 0o755
