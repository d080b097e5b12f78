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


def stacked_labels(anchors: list[tuple[float, float]], widths: list[float], height: float) -> list[float]:
    """How far (display units) to raise each label so that none covers another: a label starts at its point
    (``anchors``, display units), is ``widths[i]`` wide and ``height`` tall, and the labels are placed from the
    lowest point up, each raised above any placed label it would overlap."""
    placed: list[tuple[float, float, float]] = []  # (left, right, bottom) of each placed label
    rise = [0.0] * len(anchors)
    for i in sorted(range(len(anchors)), key=lambda k: (anchors[k][1], anchors[k][0])):
        left, right = anchors[i][0], anchors[i][0] + widths[i]
        bottom = anchors[i][1]
        clash = True
        while clash:
            clash = False
            for a, b, c in placed:
                if left < b and a < right and c - height < bottom < c + height:  # (rises only: it ends)
                    bottom, clash = c + height, True
        placed.append((left, right, bottom))
        rise[i] = bottom - anchors[i][1]
    return rise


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
    ax.set_xscale("log")
    ax.autoscale_view()
    _label(ax, [r["method"] for r in rows], points, fig.dpi)
    front = pareto_front(points)
    ax.plot([points[i][0] for i in front], [points[i][1] for i in front], "--", color="0.5", lw=0.8,
            label="Pareto front")
    ax.set_xlabel("parameters (all scenes)")
    ax.set_ylabel(label)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)
    return True


def _label(ax, names: list[str], points: list[tuple[float, float]], dpi: float, size: float = 7) -> None:
    """Each point's name beside it, raised (with a thin leader) where it would cover another's."""
    px = dpi / 72  # display units a point
    anchors = [tuple(a) for a in ax.transData.transform(points)]
    rise = stacked_labels(anchors, [0.6 * size * len(n) * px + 4 * px for n in names], 1.25 * size * px)
    for name, xy, up in zip(names, points, rise):
        leader = {"arrowstyle": "-", "lw": 0.4, "color": "0.5"} if up > 0 else None
        ax.annotate(name, xy, textcoords="offset points", xytext=(4, 4 + up / px), fontsize=size, arrowprops=leader)
