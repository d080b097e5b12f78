"""Seeds: the one scheme every random stream of a run is seeded by, and runs repeated over seeds.

Every generator of a run (batch order, augmentation, the search's sampler, BatchNorm
recalibration batches, the routers' autoencoders, the global torch seed of a scene) is seeded by
:func:`derive_seed` from a path of keys that names it: the run seed, the scene index, the phase
(``"search"``, ``"growth"``, ``"train"``, ``"proxy"``, ``"fisher"``, ``"router"``, ``"global"``) and,
inside a phase, the stream (``"sampler"``, ``"calibrate"``). Distinct paths give unrelated 63-bit
seeds, so no two runs, scenes or phases share a stream (the earlier ``seed * 1000 + index`` beside
``seed + index`` let run seed 1's first scene and run seed 0's second draw the same batches).

A comparison row (``report.method_row``) holds one run's figures. :func:`fold` turns the rows of
one method's seeds into one row of the same keys holding the means, plus ``std`` (per key, None
with one seed), ``n`` (seeds), ``seeds`` and ``per_seed`` (per key, ``{seed: value}``), so every
table and plot reads single-seed and multi-seed rows alike.
"""

from __future__ import annotations

import hashlib
from typing import Sequence

from ragstereo.core.stats import summary

FIGURES = ("fae_epe", "fae_d1", "bwt_epe", "bwt_d1", "params", "arr", "routing_accuracy", "routed_fae_epe",
           "seconds", "cpu_seconds")


def derive_seed(*keys: int | str) -> int:
    """The seed of the random stream named by ``keys`` (e.g. ``derive_seed(run_seed, scene, "train")``):
    the first 63 bits of the BLAKE2b digest of the keys, so nested names never collide by arithmetic."""
    if not keys:
        raise ValueError("derive_seed needs at least one key")
    for key in keys:
        if not isinstance(key, (int, str)) or isinstance(key, bool) or (isinstance(key, str) and "/" in key):
            raise ValueError(f"seed keys are integers or names without '/', got {key!r}")
    digest = hashlib.blake2b("/".join(str(k) for k in keys).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 1


def seed_everything(seed: int) -> None:
    """Seed the global generators (Python's, NumPy's, torch's) that network construction draws from."""
    import random

    import numpy as np
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def parse_seeds(text: str) -> list[int]:
    """``"0,1,2"`` -> ``[0, 1, 2]``; duplicates and negative seeds are refused."""
    try:
        seeds = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ValueError(f"--seeds takes comma-separated integers such as 0,1,2, got {text!r}") from None
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ValueError(f"--seeds needs distinct seeds >= 0, got {text!r}")
    return seeds


def _mean_list(lists: Sequence[Sequence[float | None]]) -> tuple[list, list]:
    columns = [summary(list(column)) for column in zip(*lists)]
    return [c["mean"] for c in columns], [c["std"] for c in columns]


def fold(rows: Sequence[dict], seeds: Sequence[int]) -> dict:
    """One row of means over the rows of one method's seeds (see the module docstring)."""
    if len(rows) != len(seeds) or not rows:
        raise ValueError("one seed per row")
    out = dict(rows[0])
    out["std"], out["per_seed"] = {}, {}
    for key in FIGURES:
        values = [r.get(key) for r in rows]
        s = summary(values)
        out[key], out["std"][key] = (s["mean"], s["std"]) if s["n"] else (None, None)
        out["per_seed"][key] = {seed: v for seed, v in zip(seeds, values)}
    out["last_epe"], out["std"]["last_epe"] = _mean_list([r["last_epe"] for r in rows])
    out["last_d1"], out["std"]["last_d1"] = _mean_list([r["last_d1"] for r in rows])
    steal = [r.get("steal") for r in rows]
    out["steal"] = summary(steal)["mean"]
    out["n"], out["seeds"] = len(rows), list(seeds)
    return out


def group(labels: Sequence[str], seeds: Sequence[int]) -> dict[str, list[int]]:
    """Positions of the runs of each label, in first-seen order; a label may hold a seed once."""
    groups: dict[str, list[int]] = {}
    for k, (label, seed) in enumerate(zip(labels, seeds)):
        if any(seeds[i] == seed for i in groups.get(label, [])):
            raise ValueError(f"two runs of {label!r} with seed {seed}")
        groups.setdefault(label, []).append(k)
    return groups
