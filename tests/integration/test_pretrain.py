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
