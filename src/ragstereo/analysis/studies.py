"""The paper's studies as data: named run variants (flags of ``ragstereo run``) and their tables.

A study lists variants; ``ragstereo study NAME`` runs each with ``run`` into ``OUT/<variant>/``
(finished runs are reused, interrupted ones resumed, as ``run`` does) and then writes
``study.md``, ``study.json`` and ``study.png`` from the runs' ``results.json`` only. With several
seeds each variant's figures are means over them (the FAE with its standard deviation).

- ``ablation``: the paper's table "Ablation study of neural unit search and architecture growth":
  fixed or searched cells, and growth of the Feature Net, the Matching Net, both or neither
  (neither: a separate network per scene, ``--growth-epochs 0``). ``# param`` is the model's
  parameters per scene (all scenes' units over the number of scenes), the reading under which the
  paper's separate networks count the same as one network.
- ``reusability``: c0 in {0, 10, 20}, gamma in {1, 2, 5}, the validation score (eq. 5, 8, 9) and
  the target phi in {Phi/3, Phi/2, Phi}, each varied alone around the defaults (c0 10, gamma 1,
  eq. 9, Phi/2), so the default run is shared by the four sub-tables.
- ``growth-trend``: RAG and Learn to Grow; per scene the new and the reused parameters of its path.
- ``router``: the Scene Router against Expert Gate's autoencoders (accuracy per scene, routed FAE), with
  the paper's inverse-MSE similarity and the -log MSE variant; meant for ``--benchmark synthetic-overlap``,
  whose scenes overlap in appearance (on ``synthetic-weather`` both routers reach 100 %).
- ``task-order``: the benchmark's order, and the easy-to-hard and hard-to-easy orders by the
  paper's difficulty (the error a single network reaches on a scene alone: the diagonal of the
  ``single`` variant, a separate base network per scene), measured first and recorded.
- ``permutations``: every order of the stream's scenes.
- ``unseen``: after the stream, a night scene (``synthetic-night``): the routed model as it is, MAD
  and full online adaptation over the night frames (``stream --adapt``), and ``learn`` of the scene;
  the error on the night test split and on every old scene afterwards, and the time per frame.
"""

from __future__ import annotations

import itertools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from ragstereo.analysis.pareto import plot_pareto
from ragstereo.analysis.report import format_value
from ragstereo.core.files import write_text
from ragstereo.core.plotting import pyplot, save_figure
from ragstereo.core.results import RunResults
from ragstereo.core.stats import mean, summary


@dataclass(frozen=True)
class Variant:
    name: str
    flags: tuple[str, ...] = ()   # options of ``ragstereo run`` (besides benchmark, preset, seeds, out)
    label: dict = field(default_factory=dict)  # the paper's row description (column -> value)


ABLATION = (
    Variant("fixed-separate", ("--search-epochs", "0", "--growth-epochs", "0"),
            {"cells search": "", "Fea. Net grow": "", "Mat. Net grow": ""}),
    Variant("searched-separate", ("--growth-epochs", "0"),
            {"cells search": "yes", "Fea. Net grow": "", "Mat. Net grow": ""}),
    Variant("searched-grow-feature", ("--grow", "feature"),
            {"cells search": "yes", "Fea. Net grow": "yes", "Mat. Net grow": ""}),
    Variant("searched-grow-matching", ("--grow", "matching"),
            {"cells search": "yes", "Fea. Net grow": "", "Mat. Net grow": "yes"}),
    Variant("fixed-grow-both", ("--search-epochs", "0"),
            {"cells search": "", "Fea. Net grow": "yes", "Mat. Net grow": "yes"}),
    Variant("rag", (), {"cells search": "yes", "Fea. Net grow": "yes", "Mat. Net grow": "yes"}),
)

REUSABILITY = (
    Variant("default", (), {"factor": "defaults", "value": "c0 10, gamma 1, eq. 9, Phi/2"}),
    Variant("c0-0", ("--c0", "0"), {"factor": "c0", "value": "0"}),
    Variant("c0-20", ("--c0", "20"), {"factor": "c0", "value": "20"}),
    Variant("gamma-2", ("--gamma", "2"), {"factor": "gamma", "value": "2 (the paper's)"}),
    Variant("gamma-5", ("--gamma", "5"), {"factor": "gamma", "value": "5"}),
    Variant("score-eq5", ("--score", "error"), {"factor": "validation score", "value": "eq. 5 (1 - sigma)"}),
    Variant("score-eq8", ("--score", "linear"), {"factor": "validation score", "value": "eq. 8 (linear)"}),
    Variant("phi-third", ("--phi-ratio", str(1 / 3)), {"factor": "target phi", "value": "Phi/3"}),
    Variant("phi-whole", ("--phi-ratio", "1"), {"factor": "target phi", "value": "Phi"}),
)
# where the default run sits in each sub-table of the paper's reusability table
REUSABILITY_DEFAULTS = {"c0": "10", "gamma": "1", "validation score": "eq. 9 (ours)", "target phi": "Phi/2"}

GROWTH_TREND = (Variant("rag", (), {"method": "rag"}),
                Variant("learn-to-grow", ("--method", "learn-to-grow"), {"method": "learn-to-grow"}))
ROUTER = (Variant("rag", (), {"method": "rag"}),
          Variant("rag-log-similarity", ("--router-similarity", "log"), {"method": "rag, -log MSE similarity"}))
REPETITION = tuple(Variant(m, ("--benchmark", "synthetic-repeat", "--method", m), {"method": m})
                   for m in ("rag", "learn-to-grow", "expert-gate", "finetune"))
SINGLE = Variant("single", ("--search-epochs", "0", "--growth-epochs", "0"), {"order": "difficulty probe"})

DESCRIPTIONS = {
    "ablation": "search and growth: fixed/searched cells x growth of Feature Net, Matching Net, both, neither",
    "reusability": "growth settings: c0 0/10/20, gamma 1/2/5, validation score eq. 5/8/9, target phi Phi/3, Phi/2, Phi",
    "growth-trend": "parameters per scene: new and reused, RAG against Learn to Grow",
    "router": "Scene Router against Expert Gate's autoencoders: routing accuracy per scene and routed error",
    "task-order": "the benchmark's order against easy-to-hard and hard-to-easy (difficulty measured first)",
    "permutations": "every order of the stream's scenes",
    "unseen": "a night scene after the stream: routed as is, MAD / full online adaptation, or learn then route",
    "repetition": "weathers that recur (synthetic-repeat): what each method reuses and forgets when a scene returns",
}
STUDIES = tuple(DESCRIPTIONS)


def static_variants(study: str, scenes: Sequence[str]) -> tuple[Variant, ...]:
    """The variants of ``study`` that need no measurement first (task-order: the probe and the given order)."""
    if study == "ablation":
        return ABLATION
    if study == "reusability":
        return REUSABILITY
    if study == "growth-trend":
        return GROWTH_TREND
    if study == "router":
        return ROUTER
    if study == "task-order":
        return (SINGLE, Variant("given", ("--order", ",".join(scenes)), {"order": "given: " + " > ".join(scenes)}))
    if study == "repetition":
        return REPETITION
    if study == "unseen":
        return ()  # not run variants: see ragstereo.cli.studies
    if study == "permutations":
        return tuple(Variant("order-" + "-".join(p), ("--order", ",".join(p)), {"order": " > ".join(p)})
                     for p in itertools.permutations(scenes))
    raise ValueError(f"unknown study {study!r}; known: {', '.join(STUDIES)}")


def difficulty_orders(probe: Sequence[RunResults]) -> tuple[dict[str, float], list[Variant]]:
    """The single-scene error of each scene (the probe's diagonal, mean over seeds) and the
    easy-to-hard and hard-to-easy variants it gives."""
    scenes = probe[0].scenes
    error = {s: sum(r.epe[i][i] for r in probe) / len(probe) for i, s in enumerate(scenes)}
    easy = sorted(scenes, key=lambda s: (error[s], s))
    return error, [Variant("easy-hard", ("--order", ",".join(easy)), {"order": "easy > hard: " + " > ".join(easy)}),
                   Variant("hard-easy", ("--order", ",".join(easy[::-1])),
                           {"order": "hard > easy: " + " > ".join(easy[::-1])})]


def run_folders(out: Path, variant: Variant, seeds: Sequence[int] | None) -> list[Path]:
    """Where ``run`` leaves a variant's results: ``OUT/<variant>/`` or ``OUT/<variant>/seed<k>/``."""
    base = Path(out) / variant.name
    return [base] if seeds is None else [base / f"seed{s}" for s in seeds]


# -- tables ---------------------------------------------------------------------------------------

def figures(runs: Sequence[RunResults]) -> dict:
    """A variant's figures, means over its seeds (``fae_epe_std`` is the spread of the FAE EPE)."""
    n = len(runs[0].scenes)
    fae = summary([r.fae.epe for r in runs])
    return {"seeds": [r.seed for r in runs], "fae_epe": fae["mean"], "fae_epe_std": fae["std"],
            "per_seed": [r.fae.epe for r in runs], "fae_d1": mean([r.fae.d1 for r in runs]),
            "bwt_epe": mean([r.bwt.epe if r.bwt else None for r in runs]), "arr": mean([r.arr for r in runs]),
            "params_per_scene": mean([r.params.total / n for r in runs]),
            "scenes": runs[0].scenes,
            "last_epe": [mean([r.last_epe[j] for r in runs]) for j in range(n)],
            "last_d1": [mean([r.last_d1[j] for r in runs]) for j in range(n)],
            "new_params": [mean([r.params.per_scene[i] - r.params.reused[i] for r in runs]) for i in range(n)],
            "reused_params": [mean([r.params.reused[i] for r in runs]) for i in range(n)],
            "routing": _routing(runs)}


def _routing(runs: Sequence[RunResults]) -> dict | None:
    if not all(r.routing and r.routing.routers for r in runs):
        return None
    names = list(runs[0].routing.routers)
    n = len(runs[0].scenes)
    return {name: {"accuracy": mean([r.routing.routers[name].accuracy for r in runs]),
                   "per_scene": [mean([r.routing.routers[name].per_scene[j] for r in runs]) for j in range(n)],
                   "fae_epe": mean([r.routing.routers[name].fae.epe for r in runs])} for name in names}


def _fae(row: dict) -> str:
    std = row.get("fae_epe_std")
    return format_value(row["fae_epe"]) + (f" ± {format_value(std)}" if std is not None else "")


def ablation_table(rows: dict[str, dict], variants: Sequence[Variant]) -> str:
    scenes = next(iter(rows.values()))["scenes"]
    head = ["cells search", "Fea. Net grow", "Mat. Net grow", "# param (M)"] + [f"{s} EPE / D1 (%)" for s in scenes] \
        + ["FAE EPE (px)", "FAE D1 (%)", "ARR (%)", "run"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for v in variants:
        r = rows[v.name]
        cells = [v.label[k] or "-" for k in head[:3]] + [format_value(r["params_per_scene"], "m")]
        cells += [f"{format_value(e)} / {format_value(d, 'pct')}" for e, d in zip(r["last_epe"], r["last_d1"])]
        cells += [_fae(r), format_value(r["fae_d1"], "pct"), format_value(r["arr"], "acc"), v.name]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def reusability_table(rows: dict[str, dict], variants: Sequence[Variant]) -> str:
    default = next(v for v in variants if v.name == "default")
    parts = []
    for factor, value in REUSABILITY_DEFAULTS.items():
        members = [(value + " (default)", default)] + [(v.label["value"], v) for v in variants
                                                        if v.label.get("factor") == factor]
        lines = [f"**{factor}**\n", f"| {factor} | FAE EPE (px) | FAE D1 (%) | ARR (%) | # param (M) | run |",
                 "|---|---|---|---|---|---|"]
        for text, v in sorted(members, key=lambda m: m[0]):
            r = rows[v.name]
            lines.append(f"| {text} | {_fae(r)} | {format_value(r['fae_d1'], 'pct')} | {format_value(r['arr'], 'acc')} | "
                         f"{format_value(r['params_per_scene'], 'm')} | {v.name} |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


def growth_table(rows: dict[str, dict], variants: Sequence[Variant]) -> str:
    scenes = next(iter(rows.values()))["scenes"]
    lines = ["| method | " + " | ".join(f"{s} new / reused" for s in scenes) + " | ARR (%) | FAE EPE (px) |",
             "|" + "---|" * (len(scenes) + 3)]
    for v in variants:
        r = rows[v.name]
        cells = [f"{format_value(n, 'int')} / {format_value(u, 'int')}" for n, u in zip(r["new_params"], r["reused_params"])]
        lines.append(f"| {v.name} | " + " | ".join(cells) + f" | {format_value(r['arr'], 'acc')} | {_fae(r)} |")
    return "\n".join(lines)


def router_table(rows: dict[str, dict], variants: Sequence[Variant]) -> str:
    tables = []
    for v in variants:
        r = rows[v.name]
        if not r["routing"]:
            tables.append(f"{v.name}: no routers")
            continue
        scenes = r["scenes"]
        lines = [f"| {v.name}: path chosen by | " + " | ".join(scenes) + " | all | FAE EPE (px) |",
                 "|" + "---|" * (len(scenes) + 3),
                 "| oracle (true scene) | " + " | ".join("100" for _ in scenes) + f" | 100 | {_fae(r)} |"]
        for name, router in r["routing"].items():
            lines.append(f"| {name} | " + " | ".join(format_value(a, "acc") for a in router["per_scene"])
                         + f" | {format_value(router['accuracy'], 'acc')} | {format_value(router['fae_epe'])} |")
        tables.append("\n".join(lines))
    return "\n\n".join(tables)


def order_table(rows: dict[str, dict], variants: Sequence[Variant]) -> str:
    lines = ["| order | FAE EPE (px) | FAE D1 (%) | BWT EPE (px) | ARR (%) | run |", "|---|---|---|---|---|---|"]
    for v in variants:
        r = rows[v.name]
        lines.append(f"| {v.label.get('order', v.name)} | {_fae(r)} | {format_value(r['fae_d1'], 'pct')} | "
                     f"{format_value(r['bwt_epe'], 'spx')} | {format_value(r['arr'], 'acc')} | {v.name} |")
    if len(variants) > 2:
        values = [rows[v.name]["fae_epe"] for v in variants]
        s = summary(values)
        lines.append(f"\nOver the {len(values)} orders: FAE EPE {format_value(s['mean'])} ± {format_value(s['std'])} px "
                     f"(min {format_value(min(values))}, max {format_value(max(values))}).")
    return "\n".join(lines)


def unseen_table(rows: dict[str, dict], old: Sequence[str]) -> str:
    head = ["approach", "night EPE (routed)", "night EPE (own path)", *old, "old scenes (mean)", "online EPE",
            "ms per frame"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in rows.items():
        cells = [format_value(r.get(k)) for k in ("unseen (routed)", "unseen (own path)", *old, "old scenes (mean)",
                                         "online EPE")]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {format_value(r.get('ms per frame'), 'ms')} |")
    return "\n".join(lines)


def repetition_table(rows: dict[str, dict], variants: Sequence[Variant]) -> str:
    scenes = next(iter(rows.values()))["scenes"]
    head = ["method", *[f"{s} EPE" for s in scenes], "FAE EPE (px)", "BWT EPE (px)", "ARR (%)",
            *[f"{s} reused (%)" for s in scenes[1:]]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for v in variants:
        r = rows[v.name]
        reuse = [format_value(u / (u + n) if u is not None and n is not None and u + n else None, "acc")
                 for u, n in zip(r["reused_params"][1:], r["new_params"][1:])]
        lines.append(f"| {v.name} | " + " | ".join(format_value(e) for e in r["last_epe"]) + f" | {_fae(r)} | "
                     f"{format_value(r['bwt_epe'], 'spx')} | {format_value(r['arr'], 'acc')} | " + " | ".join(reuse) + " |")
    return "\n".join(lines)


TABLES = {"ablation": ablation_table, "reusability": reusability_table, "growth-trend": growth_table,
          "router": router_table, "task-order": order_table, "permutations": order_table,
          "repetition": repetition_table}


def write_study(out: str | os.PathLike, study: str, variants: Sequence[Variant],
                results: dict[str, list[RunResults]], meta: dict) -> Path:
    """``study.md``, ``study.json`` and ``study.png`` in ``out`` from each variant's results."""
    out = Path(out)
    rows = {v.name: figures(results[v.name]) for v in variants}
    first = results[variants[0].name][0]
    text = (f"# Study {study} on {first.benchmark} ({first.preset} preset, {first.supervision}, "
            f"seeds {', '.join(map(str, meta.get('seeds') or [first.seed]))})\n\n{DESCRIPTIONS[study]}.\n\n"
            f"{TABLES[study](rows, variants)}\n\n"
            "FAE: mean error over all scenes after the last one (± the standard deviation over seeds where "
            "there are several); per-scene columns: after the last scene. Every variant is a `ragstereo run` "
            "in its folder, with the flags in study.json.\n\n![study](study.png)\n")
    if meta.get("difficulty"):
        text += "\nDifficulty (single-scene EPE of a base network trained on the scene alone, px): " + ", ".join(
            f"{s} {e:.3f}" for s, e in meta["difficulty"].items()) + "\n"
    data = {**meta, "study": study, "variants": [{"name": v.name, "flags": list(v.flags), "label": v.label,
                                                  **rows[v.name]} for v in variants]}
    write_text(out / "study.json", json.dumps(data, indent=2))
    _plot(rows, variants, out / "study.png", study)
    points = [{"method": v.name, "params": rows[v.name]["params_per_scene"] * len(first.scenes),
               "fae_epe": rows[v.name]["fae_epe"], "std": {"fae_epe": rows[v.name]["fae_epe_std"]}} for v in variants]
    if study in ("ablation", "reusability") and plot_pareto(points, out / "pareto.png"):
        text += "\n![FAE against parameters](pareto.png)\n"
    write_text(out / "study.md", text)
    return out / "study.md"


def _plot(rows: dict[str, dict], variants: Sequence[Variant], path: Path, study: str) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(1.8 + 0.55 * len(variants), 3.8))
    names = [v.name for v in variants]
    ax.bar(range(len(names)), [rows[n]["fae_epe"] for n in names], 0.6, color="0.8", label="mean over seeds")
    for k, n in enumerate(names):
        ax.plot([k] * len(rows[n]["per_seed"]), rows[n]["per_seed"], "o", ms=4, color="C0",
                label="one seed" if k == 0 else None)
    ax.set_xticks(range(len(names)), names, rotation=40, ha="right", fontsize=7)
    ax.set_ylabel("FAE EPE (px)")
    ax.set_title(f"study {study}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)

