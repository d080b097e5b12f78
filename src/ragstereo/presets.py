"""Named presets: the sizes of everything that scales between a smoke test and the paper.

``smoke`` runs in seconds on 2 CPU cores (tests and CI), ``cpu`` is the default of the CLI
(the embedded benchmark end to end in minutes), ``paper`` follows the paper's settings for
real data on a GPU.
"""

from __future__ import annotations

from dataclasses import dataclass

from ragstereo.data.synthetic import RenderSize


@dataclass(frozen=True)
class Preset:
    name: str
    synthetic: RenderSize  # image size and pairs per scene of the procedural benchmarks


PRESETS: dict[str, Preset] = {
    "smoke": Preset("smoke", RenderSize(height=48, width=96, train=8, test=4)),
    "cpu": Preset("cpu", RenderSize(height=120, width=264, train=100, test=25)),
    "paper": Preset("paper", RenderSize(height=400, width=881, train=400, test=100)),
}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; known: {sorted(PRESETS)}") from None
