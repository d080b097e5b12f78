"""``ragstereo evaluate``'s line per scene for the tasks whose scores are not EPE and D1."""

from __future__ import annotations

LEVELS = ("easy", "moderate", "hard")


def score_line(name: str, r: dict, output: str) -> str:
    """The line of scene ``name``'s result ``r`` for a depth model (``output`` "depth") or a detector ("boxes")."""
    if output == "depth":
        return (f"{name:14s} RMSE {r['rmse']:7.3f} m   REL {r['rel']:.3f}   log10 {r['log10']:.3f}   "
                f"δ<1.25 {100 * r['delta1']:6.2f} %   δ<1.25² {100 * r['delta2']:6.2f} %   "
                f"δ<1.25³ {100 * r['delta3']:6.2f} %   ({r['images']} pairs)")
    ap3d = " / ".join(f"{r['ap3d_' + level]:5.1f}" for level in LEVELS)
    bev = " / ".join(f"{r['apbev_' + level]:5.1f}" for level in LEVELS)
    return (f"{name:14s} AP3D {ap3d} %   AP-BEV {bev} % (easy / moderate / hard)   "
            f"({r['images']} pairs, {r['boxes']} boxes found)")
