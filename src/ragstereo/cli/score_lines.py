"""``ragstereo evaluate``'s line per scene for the tasks whose scores are not EPE and D1."""

from __future__ import annotations

from ragstereo.core.results import AP_NAMES

LEVELS = ("easy", "moderate", "hard")


def score_line(name: str, r: dict, output: str) -> str:
    """The line of scene ``name``'s result ``r`` for a depth model (``output`` "depth") or a detector ("boxes")."""
    if output == "depth":
        return (f"{name:14s} RMSE {r['rmse']:7.3f} m   REL {r['rel']:.3f}   log10 {r['log10']:.3f}   "
                f"δ<1.25 {100 * r['delta1']:6.2f} %   δ<1.25² {100 * r['delta2']:6.2f} %   "
                f"δ<1.25³ {100 * r['delta3']:6.2f} %   ({r['images']} pairs)")
    aps = "   ".join(f"{title} " + " / ".join(f"{r[f'{key}_{level}']:5.1f}" for level in LEVELS) + " %"
                     for key, title in AP_NAMES.items())
    return (f"{name:14s} {aps} (easy / moderate / hard)   "
            f"({r['images']} pairs, {r['boxes']} boxes found)")
