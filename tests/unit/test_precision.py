"""bf16 runs only where the CPU has bfloat16 instructions; elsewhere it falls back to float32 and says so once."""

import logging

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
