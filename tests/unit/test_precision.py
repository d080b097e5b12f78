"""bf16 runs only where the CPU has bfloat16 instructions; elsewhere it falls back to float32 and says so once."""

import logging

import pytest

import torch

from ragstereo.train import precision as trainer


def _autocast_inside(device, bf16) -> bool:
    with trainer.precision(device, bf16):
        return torch.is_autocast_enabled("cpu")


def test_bf16_falls_back_to_float32_without_bf16_instructions(monkeypatch, caplog):
    monkeypatch.setattr(trainer, "cpu_has_fast_bf16", lambda: False)
    trainer._warn_no_bf16.cache_clear()
    cpu = torch.device("cpu")
    with caplog.at_level(logging.WARNING, logger="ragstereo.train.precision"):
        assert not _autocast_inside(cpu, True) and not _autocast_inside(cpu, True)
    warnings = [r for r in caplog.records if "no bfloat16 instructions" in r.message]
    assert len(warnings) == 1  # one line per process, not one per forward pass
    trainer._warn_no_bf16.cache_clear()


def test_bf16_is_autocast_where_the_cpu_has_it(monkeypatch):
    monkeypatch.setattr(trainer, "cpu_has_fast_bf16", lambda: True)
    cpu = torch.device("cpu")
    assert _autocast_inside(cpu, True) and not _autocast_inside(cpu, False)


def test_the_cpu_flags_decide(monkeypatch, tmp_path):
    monkeypatch.delenv("RAGSTEREO_BF16", raising=False)
    trainer.cpu_has_fast_bf16.cache_clear()
    try:
        answer = trainer.cpu_has_fast_bf16()
        flags = open("/proc/cpuinfo").read()
        assert answer == any(f in flags.split() for f in trainer.BF16_FLAGS)
        monkeypatch.setenv("RAGSTEREO_BF16", "force")
        trainer.cpu_has_fast_bf16.cache_clear()
        assert trainer.cpu_has_fast_bf16()
    finally:
        trainer.cpu_has_fast_bf16.cache_clear()


SLOW_KERNELS = ("slow_conv", "thnn_conv")  # PyTorch's native fallbacks: 30-100x slower than oneDNN's under bf16


def _slow_share(bf16: bool, train: bool = False) -> float:
    """The share of a small network's forward pass (and, ``train``, backward) spent in PyTorch's native
    convolution kernels, at a size past the batch-1 oneDNN shortcut of ``nn.ops.Conv3d``, through the
    runner's autocast context. (At one thread PyTorch itself sends a few small float32 convolutions
    there, a few per cent of the time; emulated bfloat16 sends nearly everything.)"""
    from torch.profiler import ProfilerActivity, profile

    from ragstereo.nn.network import NetConfig, StereoNet

    torch.manual_seed(0)
    net = StereoNet(NetConfig(maxdisp=24, feature_width=2, matching_width=2)).train(train)
    left, right = torch.rand(1, 3, 120, 264), torch.rand(1, 3, 120, 264)
    with torch.inference_mode(), trainer.precision(torch.device("cpu"), bf16):
        net(left, right)  # warm-up
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        if train:
            with trainer.precision(torch.device("cpu"), bf16):
                out = net(left, right)
            out.float().mean().backward()
        else:
            with torch.inference_mode(), trainer.precision(torch.device("cpu"), bf16):
                net(left, right)
    events = prof.key_averages()
    slow = sum(e.self_cpu_time_total for e in events if any(k in e.key for k in SLOW_KERNELS))
    return slow / sum(e.self_cpu_time_total for e in events)


def test_no_op_of_the_network_falls_to_a_slow_kernel_under_the_runners_autocast():
    for bf16 in (False, True):
        for train in (False, True):
            share = _slow_share(bf16, train)
            assert share < 0.25, f"bf16={bf16} train={train}: {share:.0%} of the time in native convolution kernels"


def test_without_the_guard_this_cpu_would_take_the_slow_kernel(monkeypatch):
    # the test above means something on this CPU: bf16 autocast without bf16 instructions is slow
    if trainer.cpu_has_fast_bf16():
        pytest.skip("this CPU has bfloat16 instructions")
    monkeypatch.setattr(trainer, "cpu_has_fast_bf16", lambda: True)
    assert _slow_share(True) > 0.5
