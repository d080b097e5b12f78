import os

import pytest


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    """Synthetic benchmarks render into a per-session cache, never the user's."""
    monkeypatch.setenv("RAGSTEREO_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))
    yield
