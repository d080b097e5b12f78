"""A smoke continual run under torchrun with 2 CPU processes (gloo) against one process.

The two runs see the same global batches, seeds and decisions; they differ only in BatchNorm's
batch statistics during training, which each rank computes over its own half of the batch
(PyTorch's SyncBatchNorm has no CPU kernel; on CUDA it is used). The tolerance covers that.
"""

import pytest
import json
import os
import subprocess
import sys

TOLERANCE_PX = 0.25


def _run(args, env):
    proc = subprocess.run(args, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.mark.slow
def test_two_process_run_matches_one_process(tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    # new units from fresh weights (inherited supernet weights carry the search's own BatchNorm difference
    # into every scene and grow it past the tolerance at this size), and one sample scored per epoch (two
    # near-tied samples of the tiny smoke network reorder under that difference); one search epoch, whose
    # one score per choice point moves no probability, since the scores of two epochs differ by the same;
    # the paper's gamma 2, whose prior keeps growth's comparisons away from ties that the default's even
    # start leaves to the last digits at this size
    common = ["run", "--preset", "smoke", "--device", "cpu", "--steps", "3", "--no-inherit",
              "--search-samples", "1", "--search-epochs", "1", "--gamma", "2"]
    _run([sys.executable, "-m", "ragstereo.cli", *common, "--out", str(tmp_path / "one")], env)
    two = _run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
                "-m", "ragstereo.cli", *common, "--out", str(tmp_path / "two")], env)
    assert two.stdout.count("BWT EPE") == 1  # only rank 0 prints
    one_res = json.loads((tmp_path / "one" / "results.json").read_text())
    two_res = json.loads((tmp_path / "two" / "results.json").read_text())
    for a, b in zip(one_res["epe"], two_res["epe"]):
        for x, y in zip(a, b):
            assert (x != x and y != y) or abs(x - y) < TOLERANCE_PX, (one_res["epe"], two_res["epe"])
    assert two_res["bwt"]["epe"] == 0.0
    for i, scene in enumerate(one_res["scenes"]):  # the same sampled genotypes and growth decisions
        a = json.loads((tmp_path / "one" / "scenes" / f"{i}-{scene}.json").read_text())
        b = json.loads((tmp_path / "two" / "scenes" / f"{i}-{scene}.json").read_text())
        assert a["genotype"] == b["genotype"] and a["path"] == b["path"]
        if a["search"]:
            assert [e["trained"] for e in a["search"]["epochs"]] == [e["trained"] for e in b["search"]["epochs"]]
    lines = (tmp_path / "two" / "metrics.jsonl").read_text().splitlines()
    steps = [json.loads(line) for line in lines if '"event": "step"' in line]
    assert len(steps) == len([line for line in (tmp_path / "one" / "metrics.jsonl").read_text().splitlines()
                              if '"event": "step"' in line])  # one writer, not two
