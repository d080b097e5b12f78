"""A run killed with SIGKILL at arbitrary points and resumed with the same command ends with the
results of a run that was never interrupted."""

import pytest
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np


def _run(out, env, kill_after=None):
    cmd = [sys.executable, "-m", "ragstereo.cli", "run", "--method", "finetune", "--preset", "smoke",
           "--steps", "3", "--out", str(out)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    if kill_after is None:
        assert proc.wait(timeout=300) == 0
        return True
    try:
        proc.wait(timeout=kill_after)
        return True  # finished before the kill
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return False


@pytest.mark.slow
def test_killed_runs_resume_to_the_uninterrupted_result(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    start = time.perf_counter()
    _run(tmp_path / "whole", env)
    whole = json.loads((tmp_path / "whole" / "results.json").read_text())
    duration = time.perf_counter() - start
    rng = np.random.default_rng(7)
    out = tmp_path / "killed"
    kills, estimate = 0, duration
    for fraction in rng.uniform(0.3, 0.9, size=8):
        if _run(out, env, kill_after=fraction * estimate):
            if kills:
                break  # resumed and finished
            # The uninterrupted run was timed while the other test worker loaded the cores; this one
            # finished before its kill, so start over and kill earlier.
            shutil.rmtree(out, ignore_errors=True)
            estimate /= 2
            continue
        kills += 1
        if kills == 3:
            break
    assert kills >= 1, "no kill landed before the run finished"
    _run(out, env)  # the same command once more: resumes, or finds the run done
    again = json.loads((out / "results.json").read_text())
    assert again["epe"] == whole["epe"] and again["d1"] == whole["d1"], f"after {kills} kills"
    assert (out / "model" / "manifest.json").is_file()


def _pretrain(out, steps=12):
    from ragstereo.cli import main

    return main(["pretrain", "--out", str(out), "--preset", "smoke", "--steps", str(steps), "--pairs", "6",
                 "--device", "cpu", "--seed", "3"])


def _tensors(folder):
    from ragstereo.core.checkpoint import load_checkpoint

    return load_checkpoint(folder)[1]


@pytest.mark.parametrize("stop_in_chunk,steps_before_stop", [(2, 1), (3, 0)])
def test_an_interrupted_pretraining_resumes_bit_identically(tmp_path, monkeypatch, stop_in_chunk, steps_before_stop):
    import torch

    from ragstereo.train.trainer import Trainer

    assert _pretrain(tmp_path / "whole") == 0
    original, calls = Trainer.run, []

    def interrupted(self, steps, *args, **kwargs):
        calls.append(steps)
        if len(calls) == stop_in_chunk:
            original(self, steps_before_stop, *args, **kwargs)  # part of the chunk, then the interrupt
            raise KeyboardInterrupt
        return original(self, steps, *args, **kwargs)

    monkeypatch.setattr(Trainer, "run", interrupted)
    assert _pretrain(tmp_path / "cut") == 130
    monkeypatch.setattr(Trainer, "run", original)
    assert _pretrain(tmp_path / "cut") == 0  # the same command again: it resumes
    for kind in ("supernet", "base"):
        whole, cut = _tensors(tmp_path / "whole" / kind / "model"), _tensors(tmp_path / "cut" / kind / "model")
        assert whole.keys() == cut.keys()
        differ = [k for k in whole if not torch.equal(whole[k], cut[k])]
        assert not differ, f"{kind}: {len(differ)} tensors differ, e.g. {differ[:3]}"
    assert sorted(p.name for p in (tmp_path / "cut" / "supernet").iterdir()) == ["model", "resume-12"]
