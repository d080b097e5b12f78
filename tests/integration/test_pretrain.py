"""``ragstereo pretrain`` on the flying-objects source (smoke preset): outputs, resume, a model predict reads."""

import json

from ragstereo.cli import main
from ragstereo.models import load_model


def test_pretrain_writes_both_networks_and_continues_an_interrupted_run(tmp_path, capsys):
    out = tmp_path / "pre"
    assert main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", "4", "--pairs", "6",
                 "--device", "cpu"]) == 0
    summary = json.loads((out / "pretrain.json").read_text())
    assert summary["pairs"] == 5 and set(summary["runs"]) == {"base", "supernet"}  # 6 pairs, one held out
    assert [c["step"] for c in summary["runs"]["base"]["curve"]] == [4]  # smoke: validation every 4 steps
    base, manifest = load_model(out / "base" / "model")
    assert manifest["pretrain"]["steps_done"] == 4 and manifest["pretrain"]["source"] == "synthetic-flying"
    assert (out / "pretrain.png").stat().st_size > 1000
    # asked for more steps, the same folder continues where it stopped
    assert main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", "8", "--pairs", "6",
                 "--device", "cpu", "--no-supernet"]) == 0
    curve = json.loads((out / "base" / "model" / "manifest.json").read_text())["pretrain"]["curve"]
    assert [c["step"] for c in curve] == [4, 8]
    assert "base: 8 steps" in capsys.readouterr().out


def test_every_method_starts_from_the_pretrained_weights_with_init(tmp_path, capsys):
    import torch

    from ragstereo.continual.strategies import STRATEGIES, StrategyContext
    from ragstereo.models import Initialisation
    from ragstereo.presets import get_preset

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
