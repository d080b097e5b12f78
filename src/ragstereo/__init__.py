"""ragstereo: continual stereo matching with Reusable Architecture Growth."""

__version__ = "0.1.0"


def __getattr__(name: str):
    """``ragstereo.load_model``: the Python interface (:mod:`ragstereo.inference.api`), imported on first use so that
    ``import ragstereo`` stays light."""
    if name in ("load_model", "Model"):
        from ragstereo.inference import api

        return getattr(api, name)
    raise AttributeError(f"module 'ragstereo' has no attribute {name!r}")
