"""Self-supervised mode: no strategy reads the ground truth of a scene's training split."""

import math
from dataclasses import replace

import pytest
import torch

from ragstereo.cli import main
from ragstereo.continual.runner import run_stream
from ragstereo.continual.strategies import STRATEGIES, StrategyContext
from ragstereo.data import formats
from ragstereo.data.benchmarks import load_benchmark
from ragstereo.tasks.losses import self_supervised_loss
from ragstereo.continual.presets import get_preset

SMOKE = get_preset("smoke")
PRESET = replace(SMOKE, search=replace(SMOKE.search, epochs=1), train=replace(SMOKE.train, steps=2))


@pytest.fixture(scope="module")
def stream():
    return load_benchmark("synthetic-weather", preset="smoke", progress=False)[:2]


@pytest.fixture(scope="module")
def proxy():
    return load_benchmark("synthetic-proxy", preset="smoke", progress=False)[0]


@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_self_mode_never_reads_training_labels(name, stream, proxy, tmp_path, monkeypatch):
    forbidden = {str(r.disparity) for scene in stream for r in scene.train + scene.val}
    read = formats.DISPARITY_READERS["kitti"]
    test_reads = []

    def guarded(path):
        if str(path) in forbidden:
            raise AssertionError(f"self-supervised run read the training label {path}")
        test_reads.append(str(path))
        return read(path)

    monkeypatch.setitem(formats.DISPARITY_READERS, "kitti", guarded)
    context = StrategyContext(PRESET, torch.device("cpu"), seed=0, progress=False, supervision="self", proxy=proxy)
    res = run_stream(STRATEGIES[name](context), stream, tmp_path / "run", "synthetic-weather", "smoke",
                     progress=False)
    assert res.supervision == "self" and not math.isnan(res.fae.epe)
    assert any(p.startswith(str(proxy.train[0].disparity.parent)) for p in test_reads)  # the proxy's labels are used
    with pytest.raises(ValueError, match=r"other settings \(supervision\)"):
        run_stream(STRATEGIES[name](StrategyContext(PRESET, torch.device("cpu"), progress=False)), stream,
                   tmp_path / "run", "synthetic-weather", "smoke", progress=False)


def test_self_mode_needs_a_proxy():
    with pytest.raises(ValueError, match="proxy"):
        StrategyContext(PRESET, torch.device("cpu"), supervision="self")


def test_photometric_loss_finds_a_known_shift():
    x = torch.arange(84.0)
    y = torch.arange(32.0)[:, None]
    texture = (0.5 + 0.2 * torch.sin(2 * torch.pi * x / 23) + 0.1 * torch.sin(2 * torch.pi * (x + 2 * y) / 37))
    texture = texture.expand(1, 3, 32, 84)
    shift = 4
    left = texture[..., :-shift]   # left[x] = t[x]
    right = texture[..., shift:]   # right[x - shift] = t[x] = left[x]: disparity = shift
    d = torch.nn.Parameter(torch.full((1, 1, 1), 1.0))
    opt = torch.optim.Adam([d], lr=0.1)
    losses = []
    for _ in range(150):
        loss = self_supervised_loss(d.expand(1, *left.shape[2:]), left, right, 0.1)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.5 * losses[0]
    assert abs(float(d.detach()) - shift) < 0.3


@pytest.mark.slow
def test_cli_run_self_supervised_smoke(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--preset", "smoke", "--method", "rag", "--supervision", "self", "--out", str(out),
                 "--steps", "2"]) == 0
    assert "FAE EPE" in capsys.readouterr().out
    import json

    log = json.loads((out / "scenes" / "1-foggy.json").read_text())
    assert log["self_supervised"]["proxy"] == "proxy" and len(log["self_supervised"]["colour_target"]["mean"]) == 3


def test_self_mode_overrides_go_to_the_selfsup_settings():
    from ragstereo.cli import build_parser, resolve_preset

    args = build_parser().parse_args(["run", "--preset", "smoke", "--supervision", "self", "--c0", "7",
                                      "--phi-ratio", "0.8", "--no-colour-transfer", "--pretrain-steps", "5",
                                      "--adapt-lr", "2e-4", "--adapt-crop", "36x96"])
    preset = resolve_preset(args)
    assert (preset.selfsup.c0, preset.selfsup.phi_ratio, preset.selfsup.transfer, preset.selfsup.pretrain_steps,
            preset.selfsup.adapt_lr, preset.selfsup.adapt_crop) == (7.0, 0.8, False, 5, 2e-4, (36, 96))
    default = resolve_preset(build_parser().parse_args(["run", "--preset", "smoke", "--supervision", "self"]))
    assert (default.selfsup.c0, default.selfsup.phi_ratio, default.selfsup.transfer) == (5.0, 1.0, True)


def test_zero_training_steps_are_kept_and_negative_counts_refused(capsys):
    from ragstereo.cli import build_parser, main, resolve_preset

    args = build_parser().parse_args(["run", "--preset", "smoke", "--supervision", "self", "--steps", "0"])
    assert resolve_preset(args).selfsup.adapt_steps == 0  # the proxy-only ablation: no adaptation to the scene
    for option in ("--steps", "--search-epochs", "--growth-epochs", "--pretrain-steps"):
        with pytest.raises(SystemExit) as exit_:
            main(["run", "--preset", "smoke", option, "-1"])
        assert exit_.value.code == 2 and "at least 0 expected" in capsys.readouterr().err


def test_adaptation_learning_rate_applies_to_the_self_supervised_training_only(proxy):
    from ragstereo.continual.strategies.finetune import Finetune

    preset = replace(PRESET, selfsup=replace(PRESET.selfsup, adapt_lr=1e-5, adapt_crop=(24, 48), adapt_steps=7))
    strategy = Finetune(StrategyContext(preset, torch.device("cpu"), supervision="self", proxy=proxy))
    adapt = strategy.view.train_config()
    assert (adapt.lr, adapt.crop, adapt.steps, adapt.supervision) == (1e-5, (24, 48), 7, "self")
    assert strategy.view.train_config(steps=2).steps == 2
    default = Finetune(StrategyContext(PRESET, torch.device("cpu"), supervision="self", proxy=proxy)).view.train_config()
    assert (default.lr, default.crop, default.steps) == (PRESET.train.lr, PRESET.train.crop, PRESET.train.steps)
    supervised = Finetune(StrategyContext(preset, torch.device("cpu"))).view.train_config()
    assert (supervised.lr, supervised.crop, supervised.supervision) == (PRESET.train.lr, PRESET.train.crop, "supervised")
    with pytest.raises(SystemExit) as exit_:  # refused by the option's type, before anything runs
        main(["run", "--preset", "smoke", "--supervision", "self", "--adapt-lr", "0"])
    assert exit_.value.code == 2


@pytest.mark.parametrize("crop", ["12", "36,96", "0x48"])
def test_bad_adaptation_crop_is_refused(crop, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--preset", "smoke", "--supervision", "self", "--adapt-crop", crop])
    assert exit_.value.code == 2 and "--adapt-crop" in capsys.readouterr().err
