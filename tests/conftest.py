import pytest


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    """Synthetic benchmarks render into a per-session cache, never the user's (module- and
    session-scoped fixtures included, so this is a session fixture that sets the variable itself)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("RAGSTEREO_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))
    yield
    mp.undo()
