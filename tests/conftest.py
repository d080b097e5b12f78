import importlib.util
import os
from pathlib import Path

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    # one worker per core (pyproject's -n): each worker, and every process a test starts, computes on one
    # thread, before torch is imported; two 2-thread workers on two cores would spin against each other
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_var] = "1"


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    """Synthetic benchmarks render into a per-session cache, never the user's (module- and
    session-scoped fixtures included, so this is a session fixture that sets the variable itself)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("RAGSTEREO_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))
    yield
    mp.undo()


@pytest.fixture(scope="session")
def smoke_rag_run(tmp_path_factory):
    """A finished ``ragstereo run`` (RAG, smoke preset, seed 0) that tests read and never change; what
    it printed is in ``printed.txt`` beside it. Made once per test session."""
    import contextlib
    import io

    from ragstereo.cli import main

    out = tmp_path_factory.mktemp("smoke-rag") / "run"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["run", "--preset", "smoke", "--out", str(out), "--device", "cpu"]) == 0
    (out.parent / "printed.txt").write_text(printed.getvalue())
    return out


@pytest.fixture(scope="session")
def weather_stream():
    """The smoke ``synthetic-weather`` stream (four scenes), rendered once per session."""
    from ragstereo.data.benchmarks import load_benchmark

    return load_benchmark("synthetic-weather", preset="smoke", progress=False)


@pytest.fixture(scope="session")
def weight_hashes():
    """``hashes(module)`` or ``hashes({name: module})``: a SHA-256 per tensor of the state dict(s), for
    bit-identity checks (names prefixed by the mapping's keys)."""
    import hashlib

    def digest(v):
        return hashlib.sha256(v.detach().contiguous().numpy().tobytes()).hexdigest()

    def hashes(modules):
        if isinstance(modules, dict):
            return {f"{n}.{k}": digest(v) for n, m in modules.items() for k, v in m.state_dict().items()}
        return {k: digest(v) for k, v in modules.state_dict().items()}

    return hashes


@pytest.fixture
def sensitive_net():
    """A fresh smoke-sized network whose BatchNorm statistics were taken on textured shifted pairs:
    unlike one with the initial statistics, its disparity depends on both images (as a trained
    network's does), so comparisons of two ways to run it can fail."""
    import torch

    from ragstereo.inference.export import shifted_pair
    from ragstereo.nn.network import NetConfig, StereoNet

    torch.manual_seed(0)
    net = StereoNet(NetConfig(maxdisp=24, feature_width=4, matching_width=4))
    for m in net.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.momentum = None  # a cumulative average over the calibration passes
    generator = torch.Generator().manual_seed(1)
    net.train()
    with torch.no_grad():
        for d in (2, 5, 8):
            net(*shifted_pair((48, 96), d, generator))
    return net.eval()


@pytest.fixture
def strip_digest():
    """Turns a checkpoint folder into one saved before its weights carried the model section's digest
    (so that what the digest catches first, the checks behind it still meet)."""
    import json

    from safetensors.torch import load_file, save_file

    def strip(folder):
        weights = folder / json.loads((folder / "manifest.json").read_text())["weights"]
        save_file(load_file(weights), weights)

    return strip


@pytest.fixture(scope="session")
def benchmark_script():
    """A loader of ``benchmarks/<name>.py`` as a module (the scripts are not a package)."""
    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    return load
