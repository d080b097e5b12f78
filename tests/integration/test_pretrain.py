"""``ragstereo pretrain`` on the flying-objects source (smoke preset): outputs, resume, a model predict reads."""

import json

import pytest

from ragstereo.cli import main
from ragstereo.inference.model import load_model


@pytest.mark.slow
def test_pretrain_writes_the_pool_and_its_base_path_and_continues_an_interrupted_run(tmp_path, capsys):
    import torch

    from ragstereo.core.checkpoint import load_checkpoint
    from ragstereo.nn.genotype import BASE_GENOTYPE
    from ragstereo.nn.network import StereoNet
    from ragstereo.continual.presets import get_preset

    out = tmp_path / "pre"
    assert main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", "4", "--pairs", "6",
                 "--device", "cpu", "--supernet-steps", "8"]) == 0
    summary = json.loads((out / "pretrain.json").read_text())
    assert summary["pairs"] == 5 and set(summary["runs"]) == {"supernet"}  # 6 pairs, one held out
    assert [c["step"] for c in summary["runs"]["supernet"]["curve"]] == [4, 8]  # smoke: validation every 4 steps
    base, manifest = load_model(out / "base" / "model")
    assert manifest["pretrain"]["steps_done"] == 8 and manifest["pretrain"]["source"] == "synthetic-flying"
    assert manifest["pretrain"]["from_pool"] is True
    # the base network is the pool's base path, tensor for tensor
    pool_manifest, tensors = load_checkpoint(out / "supernet" / "model")
    assert pool_manifest["model"]["paths"] == "genotype"
    pool = StereoNet(get_preset("smoke").net, supernet=True)
    pool.load_state_dict(tensors)
    path, saved = pool.subnet(BASE_GENOTYPE).state_dict(), load_checkpoint(out / "base" / "model")[1]
    assert path.keys() == saved.keys()
    assert all(torch.equal(path[k], v) for k, v in saved.items())
    assert (out / "pretrain.png").stat().st_size > 1000
    assert "base: the weight pool's base path" in capsys.readouterr().out
    # the pool's base is not continued as a base network of its own
    assert main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", "8", "--pairs", "6",
                 "--device", "cpu", "--no-supernet"]) != 0
    assert "base path of the weight pool" in capsys.readouterr().err
    # asked for more steps, the same folder continues where it stopped
    alone = tmp_path / "alone"
    assert main(["pretrain", "--out", str(alone), "--preset", "smoke", "--steps", "4", "--pairs", "6",
                 "--device", "cpu", "--no-supernet"]) == 0
    assert main(["pretrain", "--out", str(alone), "--preset", "smoke", "--steps", "8", "--pairs", "6",
                 "--device", "cpu", "--no-supernet"]) == 0
    curve = json.loads((alone / "base" / "model" / "manifest.json").read_text())["pretrain"]["curve"]
    assert [c["step"] for c in curve] == [4, 8]
    assert "base: 8 steps" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("source", ["synthetic-flying-planes", "synthetic-dots", "synthetic-dots-surfaces",
                                    "synthetic-photo-planes"])
def test_pretrain_on_another_source_records_it_and_refuses_to_continue_another_source(tmp_path, capsys, source):
    out = tmp_path / "pre"
    assert main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", "2", "--pairs", "4",
                 "--device", "cpu", "--no-supernet", "--source", source]) == 0
    assert json.loads((out / "pretrain.json").read_text())["source"] == source
    _, manifest = load_model(out / "base" / "model")
    assert manifest["pretrain"]["source"] == source
    capsys.readouterr()
    assert main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", "4", "--pairs", "4",
                 "--device", "cpu", "--no-supernet"]) != 0
    assert f"holds a pretraining on {source}, not synthetic-flying" in capsys.readouterr().err


@pytest.mark.slow
def test_every_method_starts_from_the_pretrained_weights_with_init(tmp_path, capsys):
    import torch

    from ragstereo.continual.strategies import STRATEGIES, StrategyContext
    from ragstereo.inference.pretrained import Initialisation
    from ragstereo.continual.presets import get_preset

    out = tmp_path / "pre"
    assert main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", "1", "--pairs", "4",
                 "--device", "cpu"]) == 0
    preset = get_preset("smoke")
    init = Initialisation(out, preset.net)
    base = init.base.state_dict()
    for name in ("finetune", "ewc", "icarl", "joint"):
        strategy = STRATEGIES[name](StrategyContext(preset, torch.device("cpu"), progress=False, init=init))
        assert all(torch.equal(v, base[k]) for k, v in strategy.net.state_dict().items()), name
    # RAG's search starts from the pretrained supernet (no training steps here: its weights are those)
    from ragstereo.data.benchmarks import load_benchmark
    from ragstereo.search import cells

    scene = load_benchmark("synthetic-weather", preset="smoke", progress=False)[0]
    from dataclasses import replace

    short = replace(preset, search=replace(preset.search, epochs=0 + 1, steps_per_epoch=0))
    genotype, _, supernet = cells.search_cells(scene.train, scene.val, short.net, short.train, short.search,
                                               torch.device("cpu"), 0, progress=False, start=init.supernet)
    assert all(torch.equal(v, init.supernet.state_dict()[k]) for k, v in supernet.state_dict().items()
               if "running" not in k and "num_batches" not in k)
    # a run records where it started, and another start cannot resume it
    run = tmp_path / "run"
    assert main(["run", "--preset", "smoke", "--method", "finetune", "--out", str(run), "--device", "cpu",
                 "--init", str(out)]) == 0
    import yaml

    assert yaml.safe_load((run / "config.yaml").read_text())["init"]["steps"] == 1
    assert main(["run", "--preset", "smoke", "--method", "finetune", "--out", str(run), "--device", "cpu"]) == 2
    assert "init" in capsys.readouterr().err
    # RAG's new units come from one source: the pretrained base whole where the scene keeps the base genotype
    rag = tmp_path / "rag"
    assert main(["run", "--preset", "smoke", "--method", "rag", "--out", str(rag), "--device", "cpu",
                 "--init", str(out), "--steps", "0", "--order", "0"]) == 0
    log = json.loads(next((rag / "scenes").glob("0-*.json")).read_text())
    whole = {name: len(unit.state_dict()) for name, unit in init.base.units.items()}
    from ragstereo.nn.genotype import BASE_GENOTYPE, Genotype

    if Genotype.from_dict(log["genotype"]) == BASE_GENOTYPE:
        assert log["base_tensors"] == whole
    else:  # a searched genotype takes every tensor from the searched pool
        assert log["base_tensors"] is None


@pytest.mark.slow
def test_shipped_weights_are_the_default_start_and_predict_needs_no_model(tmp_path, monkeypatch, capsys):
    import shutil

    import numpy as np
    import torch
    import yaml

    from ragstereo.data import formats
    from ragstereo.inference import pretrained as models, shipped
    from ragstereo.continual.presets import get_preset

    monkeypatch.setattr(shipped, "PRETRAINED", tmp_path / "shipped")
    left, right = tmp_path / "l.png", tmp_path / "r.png"
    image = (np.random.default_rng(0).random((24, 36, 3)) * 255).astype(np.uint8)
    formats.write_image(left, image), formats.write_image(right, image)
    assert main(["predict", "--left", str(left), "--right", str(right), "--out", str(tmp_path / "d.png")]) == 2
    assert "no pretrained model ships" in capsys.readouterr().err
    assert models.resolve_initialisation("pretrained", get_preset("smoke").net) is None  # none ships: scratch

    out = tmp_path / "pre"
    assert main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", "1", "--pairs", "4",
                 "--device", "cpu"]) == 0
    shutil.copytree(out, tmp_path / "shipped" / "smoke")
    init = models.resolve_initialisation("pretrained", get_preset("smoke").net)
    weights = {kind: json.loads((out / kind / "model" / "manifest.json").read_text())["weights"]
               for kind in ("base", "supernet")}
    assert init.describe() == {"folder": "pretrained:smoke", "steps": 1, "supernet": True, "supernet_steps": 1,
                               "weights": weights}  # the files' names hold their digests
    assert models.resolve_initialisation("pretrained", get_preset("cpu").net) is None  # another network
    run = tmp_path / "run"
    assert main(["run", "--preset", "smoke", "--method", "finetune", "--out", str(run), "--device", "cpu"]) == 0
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["init"]["folder"] == "pretrained:smoke"
    # the run's config names the shipped weights and repeats from them; a scratch start is another run
    again = tmp_path / "again"
    assert main(["run", "--config", str(run / "config.yaml"), "--out", str(again), "--device", "cpu"]) == 0
    assert yaml.safe_load((again / "config.yaml").read_text())["init"] == config["init"]
    # a finished run of a shipped base of the same name and steps but other weights is not this base's
    finetune = ["run", "--preset", "smoke", "--method", "finetune", "--out", str(again), "--device", "cpu"]
    other = dict(config, init=dict(config["init"], weights=dict(weights, base="weights-0123456789abcdef.safetensors")))
    (again / "config.yaml").write_text(yaml.safe_dump(other, sort_keys=False))
    assert main(finetune) == 2 and "init.weights.base" in capsys.readouterr().err
    older = dict(config, init={k: v for k, v in config["init"].items() if k != "weights"})  # recorded before weights were
    (again / "config.yaml").write_text(yaml.safe_dump(older, sort_keys=False))
    assert main(finetune) == 0 and "finetune: reusing" in capsys.readouterr().out
    assert main(["run", "--preset", "smoke", "--method", "finetune", "--out", str(run), "--device", "cpu",
                 "--init", "scratch"]) == 2
    assert main(["predict", "--left", str(left), "--right", str(right), "--out", str(tmp_path / "d.npy"),
                 "--no-polish"]) == 0  # the network's own answer: which weights answered
    net, _ = load_model(tmp_path / "shipped" / "smoke" / "base" / "model")
    with torch.no_grad():
        to_t = lambda im: torch.from_numpy(np.ascontiguousarray(im.transpose(2, 0, 1)))[None]
        want = net(to_t(formats.read_image(left)), to_t(formats.read_image(right)))[0].numpy()
    got, _ = formats.read_npy_disparity(tmp_path / "d.npy")
    assert np.abs(got - want).max() < 1e-5
    assert main(["run", "--preset", "smoke", "--method", "finetune", "--out", str(run), "--device", "cpu",
                 "--init", "pretrained:gone"]) == 2


def test_pretrain_records_its_retexture_share_and_refuses_to_continue_with_another(tmp_path, capsys):
    out = tmp_path / "pre"
    assert main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", "2", "--pairs", "4",
                 "--device", "cpu", "--no-supernet", "--retexture", "0.5"]) == 0
    assert json.loads((out / "pretrain.json").read_text())["retexture"] == 0.5
    assert load_model(out / "base" / "model")[1]["pretrain"]["retexture"] == 0.5
    capsys.readouterr()
    assert main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", "4", "--pairs", "4",
                 "--device", "cpu", "--no-supernet"]) != 0
    assert "with --retexture 0.5, not 0.0" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["pretrain", "--out", str(tmp_path / "other"), "--retexture", "1.5"])
    assert exit_info.value.code == 2 and "at most 1 expected" in capsys.readouterr().err
    assert not (tmp_path / "other").exists()



def test_pretrain_trains_at_the_crop_given_records_it_and_refuses_another_or_one_too_large(tmp_path, capsys):
    out = tmp_path / "pre"
    assert main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", "2", "--pairs", "4",
                 "--device", "cpu", "--no-supernet", "--crop", "24x48"]) == 0
    assert json.loads((out / "pretrain.json").read_text())["crop"] == [24, 48]
    assert load_model(out / "base" / "model")[1]["pretrain"]["crop"] == [24, 48]
    capsys.readouterr()
    assert main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", "4", "--pairs", "4",
                 "--device", "cpu", "--no-supernet"]) != 0  # the preset's crop now: not this pretraining's
    assert "with --crop 24x48, not 36x72" in capsys.readouterr().err
    assert main(["pretrain", "--out", str(tmp_path / "other"), "--preset", "smoke", "--crop", "64x96"]) == 2
    assert "larger than the smoke preset's frames (48x96)" in capsys.readouterr().err
    assert not (tmp_path / "other").exists()


def test_a_pretraining_folder_of_another_network_is_not_continued(tmp_path):
    from dataclasses import replace

    from ragstereo.core.checkpoint import CheckpointError
    from ragstereo.inference.pretrained import Initialisation
    from ragstereo.nn.network import StereoNet
    from ragstereo.continual.presets import get_preset
    from ragstereo.continual.pretrain import _resume

    out = tmp_path / "pre"
    assert main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", "2", "--pairs", "4",
                 "--device", "cpu", "--no-supernet"]) == 0
    config = get_preset("smoke").net
    assert _resume(out / "base" / "model", StereoNet(config), "synthetic-flying")[0] == 2
    wider = StereoNet(replace(config, feature_width=config.feature_width * 2))
    with pytest.raises(ValueError, match=r"another network \(its feature_width differ"):
        _resume(out / "base" / "model", wider, "synthetic-flying")
    with pytest.raises(CheckpointError, match=r"another network \(its feature_width differ"):  # nor started from
        Initialisation(out, wider.config)


@pytest.mark.slow
def test_a_pretraining_can_start_from_another_and_records_it(tmp_path, capsys):
    import torch

    from ragstereo.core.checkpoint import load_checkpoint
    from ragstereo.inference.pretrained import Initialisation
    from ragstereo.continual.presets import get_preset
    from ragstereo.continual.pretrain import pretrain_one

    first, second = tmp_path / "dots", tmp_path / "flying"
    assert main(["pretrain", "--out", str(first), "--preset", "smoke", "--steps", "2", "--pairs", "4",
                 "--device", "cpu", "--no-supernet", "--source", "synthetic-dots"]) == 0
    assert main(["pretrain", "--out", str(second), "--preset", "smoke", "--steps", "2", "--pairs", "4",
                 "--device", "cpu", "--no-supernet", "--init", str(first)]) == 0
    init = load_model(second / "base" / "model")[1]["pretrain"]["init"]
    assert init == {"folder": str(first.resolve()), "steps": 2}
    capsys.readouterr()
    # continued from another start (here: scratch) it is refused, not mixed
    assert main(["pretrain", "--out", str(second), "--preset", "smoke", "--steps", "4", "--pairs", "4",
                 "--device", "cpu", "--no-supernet"]) != 0
    assert "started from" in capsys.readouterr().err
    # with a learning rate of 0 the weights (not the batch-norm statistics) stay those it started from
    from dataclasses import replace

    from ragstereo.data.benchmarks import load_benchmark

    preset = get_preset("smoke")
    preset = replace(preset, train=replace(preset.train, lr=0.0))
    source = load_benchmark("synthetic-flying", None, "smoke", 0, progress=False)[0]
    start = Initialisation(first, preset.net)
    pretrain_one("base", tmp_path / "frozen", preset, source, 1, 0, torch.device("cpu"), progress=False, init=start)
    _, after = load_checkpoint(tmp_path / "frozen" / "base" / "model")
    assert after.keys() == start.base.state_dict().keys()
    assert all(torch.equal(after[k], v) for k, v in start.base.named_parameters())
    # the first has no supernet: the supernet starts from its base network's ops, and says so
    pretrain_one("supernet", tmp_path / "frozen", preset, source, 1, 0, torch.device("cpu"), progress=False,
                 init=start)
    manifest, tensors = load_checkpoint(tmp_path / "frozen" / "supernet" / "model")
    assert manifest["pretrain"]["init"] == {"folder": str(first.resolve()), "steps": 2, "from": "base"}
    from ragstereo.nn.cell import inherit_weights
    from ragstereo.nn.network import StereoNet

    supernet, back = StereoNet(preset.net, supernet=True), StereoNet(preset.net)
    supernet.load_state_dict(tensors)
    for name, unit in back.units.items():
        inherit_weights(unit, supernet.units[name])
    assert all(torch.equal(back.state_dict()[k], v) for k, v in start.base.named_parameters())


@pytest.mark.slow
def test_the_dots_curriculum_is_its_four_commands_run_one_after_another(tmp_path, capsys, caplog):
    import logging

    import torch

    from ragstereo.core.checkpoint import load_checkpoint

    common = ["--preset", "smoke", "--steps", "2", "--pairs", "4", "--device", "cpu"]
    one, two, three, four = tmp_path / "one", tmp_path / "two", tmp_path / "three", tmp_path / "four"
    assert main(["pretrain", "--out", str(one), "--source", "synthetic-dots", "--no-supernet", *common]) == 0
    assert main(["pretrain", "--out", str(two), "--source", "synthetic-dots-surfaces", "--no-supernet",
                 "--init", str(one), *common]) == 0
    assert main(["pretrain", "--out", str(three), "--source", "synthetic-dots-surfaces", "--init", str(two),
                 "--seed", "1", "--no-supernet", *common]) == 0
    assert main(["pretrain", "--out", str(four), "--source", "synthetic-dots-surfaces", "--init", str(three),
                 "--seed", "1", *common]) == 0
    out = tmp_path / "curriculum"
    capsys.readouterr()
    caplog.set_level(logging.INFO, logger="ragstereo.continual.pretrain")
    assert main(["pretrain", "--out", str(out), "--curriculum", "dots", *common]) == 0
    printed = capsys.readouterr()
    assert "stage 1: synthetic-dots, seed 0" in printed.out
    assert "stage 2: synthetic-dots-surfaces, seed 0" in printed.out
    assert "curriculum dots, stage 4/4: synthetic-dots-surfaces, seed 1, weight pool" in caplog.text
    for kind in ("base", "supernet"):
        manifest, tensors = load_checkpoint(out / kind / "model")
        _, expected = load_checkpoint(four / kind / "model")
        assert tensors.keys() == expected.keys()
        assert all(torch.equal(tensors[k], v) for k, v in expected.items()), kind
        assert manifest["pretrain"]["curriculum"] == {"name": "dots", "stage": 4, "stages": 4}
        assert manifest["pretrain"]["source"] == "synthetic-dots-surfaces" and manifest["pretrain"]["seed"] == 1
    stage_three = out / "stages" / "3-synthetic-dots-surfaces"
    assert load_model(out / "base" / "model")[1]["pretrain"]["init"]["folder"] == str(stage_three.resolve())
    assert not (stage_three / "supernet").exists()
    summary = json.loads((out / "pretrain.json").read_text())
    assert [(s["source"], s["seed"], s["networks"]) for s in summary["curriculum"]["stages"]] == [
        ("synthetic-dots", 0, ["base"]), ("synthetic-dots-surfaces", 0, ["base"]),
        ("synthetic-dots-surfaces", 1, ["base"]), ("synthetic-dots-surfaces", 1, ["supernet"])]
    assert (out / "pretrain.png").stat().st_size > 1000
    # run again, every stage is found complete and the weights stay
    assert main(["pretrain", "--out", str(out), "--curriculum", "dots", *common]) == 0
    _, again = load_checkpoint(out / "base" / "model")
    assert all(torch.equal(again[k], v) for k, v in load_checkpoint(four / "base" / "model")[1].items())
    capsys.readouterr()
    assert main(["pretrain", "--out", str(tmp_path / "x"), "--curriculum", "dots", "--source", "synthetic-dots",
                 *common]) != 0
    assert "leave out --source" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_a_pretraining_is_not_continued_with_another_seed_or_number_of_pairs(tmp_path, capsys):
    out = tmp_path / "pre"
    common = ["pretrain", "--out", str(out), "--preset", "smoke", "--device", "cpu", "--no-supernet"]
    assert main(common + ["--steps", "2", "--pairs", "4"]) == 0
    capsys.readouterr()
    assert main(common + ["--steps", "4", "--pairs", "4", "--seed", "1"]) != 0
    assert "with --seed 0, not 1" in capsys.readouterr().err
    assert main(common + ["--steps", "4", "--pairs", "6"]) != 0
    assert "with --pairs 3, not 5" in capsys.readouterr().err  # training pairs: one in four held out
    assert main(common + ["--steps", "4", "--pairs", "4"]) == 0


@pytest.mark.slow
def test_the_photos_curriculum_goes_on_from_the_dots_pool_to_a_pool_on_photographs(tmp_path):
    from ragstereo.continual.pretrain import CURRICULA
    from ragstereo.core.checkpoint import load_checkpoint

    assert CURRICULA["photos"][:-1] == CURRICULA["dots"]
    out = tmp_path / "photos"
    assert main(["pretrain", "--out", str(out), "--curriculum", "photos", "--preset", "smoke", "--steps", "2",
                 "--pairs", "4", "--device", "cpu"]) == 0
    stage_four = out / "stages" / "4-synthetic-dots-surfaces"
    assert (stage_four / "supernet" / "model").is_dir()  # the dots pool, no longer the last stage
    for kind in ("base", "supernet"):
        manifest = load_checkpoint(out / kind / "model")[0]["pretrain"]
        assert manifest["source"] == "synthetic-photo-planes" and manifest["seed"] == 2
        assert manifest["curriculum"] == {"name": "photos", "stage": 5, "stages": 5}
        assert manifest["init"]["folder"] == str(stage_four.resolve())  # the pool goes on from the dots pool
