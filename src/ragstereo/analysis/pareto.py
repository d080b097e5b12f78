"""FAE against parameters: what each method's error costs in network size."""

from __future__ import annotations

import os

from ragstereo.core.plotting import pyplot, save_figure


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats on both axes (fewer parameters and lower error),
    in order of parameters."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], float("inf")
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def plot_pareto(rows: list[dict], path: str | os.PathLike, label: str = "FAE EPE (px)") -> bool:
    """Each row's FAE EPE (with its standard deviation over seeds, where folded) against its parameters,
    log scale, the Pareto front joined; False (nothing written) where no row has both."""
    rows = [r for r in rows if r.get("params") and r.get("fae_epe") is not None]
    if not rows:
        return False
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    points = [(float(r["params"]), float(r["fae_epe"])) for r in rows]
    for r, (x, y) in zip(rows, points):
        std = r.get("std", {})
        ax.errorbar(x, y, yerr=std.get("fae_epe"), xerr=std.get("params"), fmt="o", ms=5, capsize=2)
        ax.annotate(r["method"], (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
    front = pareto_front(points)
    ax.plot([points[i][0] for i in front], [points[i][1] for i in front], "--", color="0.5", lw=0.8,
            label="Pareto front")
    ax.set_xscale("log")
    ax.set_xlabel("parameters (all scenes)")
    ax.set_ylabel(label)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)
    return True
