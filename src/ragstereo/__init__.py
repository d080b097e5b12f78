"""ragstereo: continual stereo matching with Reusable Architecture Growth."""

__version__ = "0.1.0"


def __getattr__(name: str):
    """The Python interface, imported on first use so that ``import ragstereo`` stays light:
    ``load_model`` and ``Model`` (:mod:`ragstereo.inference.api`: predict one pair), ``stream``
    (a sequence of frames), ``run`` and ``learn`` (:mod:`ragstereo.continual.api`: the run-shaped commands)."""
    if name in ("load_model", "Model", "stream"):
        from ragstereo.inference import api

        return getattr(api, name)
    if name in ("run", "learn"):
        from ragstereo.continual import api

        return getattr(api, name)
    raise AttributeError(f"module 'ragstereo' has no attribute {name!r}")
