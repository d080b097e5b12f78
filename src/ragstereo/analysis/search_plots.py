"""How the search probabilities moved, from a run's ``scenes/<i>-<scene>.json`` logs.

One panel per scene: the probability of the conv op on each of the 18 choice points of the cell
search (Feature Net edges solid, Matching Net edges dashed) over the search epochs, and, from
the second scene, the probability of the new unit on each layer over the growth epochs. Flat
lines at 0.5 are a search that learnt nothing.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ragstereo.core.plotting import pyplot, save_figure


def search_logs(run_dir: str | os.PathLike) -> list[dict]:
    """The scene logs of a run folder, in scene order (empty when there are none)."""
    folder = Path(run_dir) / "scenes"
    if not folder.is_dir():
        return []
    files = sorted(folder.glob("*.json"), key=lambda p: int(p.name.split("-", 1)[0]) if p.name[0].isdigit() else 0)
    return [json.loads(p.read_text()) for p in files]


def guard_table(run_dir: str | os.PathLike) -> str | None:
    """Markdown: per scene where the base guard ran, both candidates' validation EPE after the trial
    and the genotype kept (None when it never ran)."""
    rows = [(log["scene"], log["guard"]) for log in search_logs(run_dir) if log.get("guard")]
    if not rows:
        return None
    lines = ["| scene | derived: val EPE | base: val EPE | kept | trial steps |", "|---|---|---|---|---|"]
    lines += [f"| {scene} | {g['val']['derived']['epe']:.3f} | {g['val']['base']['epe']:.3f} | {g['kept']} "
              f"| {g['steps']} |" for scene, g in rows]
    return "\n".join(lines)


def forward_log(log: dict) -> bool:
    """Whether a scene log's search is the forward-only one (candidates scored, no epochs)."""
    return (log.get("search") or {}).get("method") == "forward"


def plot_search(run_dir: str | os.PathLike, path: str | os.PathLike) -> bool:
    """Write the figure; False (nothing written) when no scene holds a search or growth log."""
    logs = [log for log in search_logs(run_dir) if log.get("search") or log.get("growth")]
    if not logs:
        return False
    plt = pyplot()

    fig, axes = plt.subplots(2, len(logs), figsize=(3.2 * len(logs), 5.4), squeeze=False, sharey="row")
    for k, log in enumerate(logs):
        top, bottom = axes[0][k], axes[1][k]
        search = log.get("search")
        if search and forward_log(log):  # no epochs: each candidate's score, the base first
            epes = [c["epe"] for c in search["candidates"]]
            top.plot(range(len(epes)), epes, "o", ms=3, color="0.5")
            top.plot([0], [epes[0]], "o", ms=6, color="C0", label="base")
            top.plot([search["chosen"]], [epes[search["chosen"]]], "x", ms=8, color="C3", label="chosen")
            top.legend(fontsize=7)
        elif search:
            epochs = search["epochs"]
            for c, (part, _) in enumerate(search["choices"]):
                top.plot([e["epoch"] + 1 for e in epochs], [e["probs"][c][0] for e in epochs],
                         "-" if part == "feature" else "--", lw=0.8)
        top.set_title(f"{log['scene']}: cell search", fontsize=9)
        if not forward_log(log):
            top.axhline(0.5, color="0.6", lw=0.5)
        top.set_xlabel("candidate" if forward_log(log) else "epoch", fontsize=8)
        growth = log.get("growth")
        if growth:
            epochs = growth["epochs"]
            for layer in range(len(epochs[0]["probs"])):
                bottom.plot([e["epoch"] + 1 for e in epochs], [e["probs"][layer][-1] for e in epochs], lw=0.8)
            bottom.set_title(f"{log['scene']}: growth", fontsize=9)
            bottom.yaxis.set_tick_params(labelleft=True)  # the first scene has no growth panel to carry them
        else:
            bottom.axis("off")
        bottom.set_xlabel("epoch", fontsize=8)
    forward = any(forward_log(log) for log in logs)
    axes[0][0].set_ylabel("val EPE per candidate (px)" if forward else "p(conv) per edge", fontsize=8)
    first_growth = next((k for k, log in enumerate(logs) if log.get("growth")), None)
    if first_growth is not None:
        axes[1][first_growth].set_ylabel("p(new unit) per layer", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return True
