"""Tables and plots from ``results.json`` files only (read as :class:`~ragstereo.core.results.RunResults`):
one run (``ragstereo report``) or a comparison of methods on one benchmark (``ragstereo compare``)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from ragstereo.analysis.pareto import plot_pareto
from ragstereo.core.files import write_text
from ragstereo.core.results import AP_NAMES, RunResults, format_results, relabel
from ragstereo.analysis.search_plots import guard_table, plot_search
from ragstereo.core.seeds import fold, group
from ragstereo.core.stats import best_and_ties, pair_verdicts
from ragstereo.core.plotting import pyplot, save_figure

COLUMNS = ("method", "FAE EPE (px)", "FAE D1 (%)", "BWT EPE (px)", "BWT D1 (%)", "parameters", "ARR (%)",
           "routing acc. (%)", "routed FAE EPE (px)", "wall time (s)", "CPU time (s)")


def method_row(results: RunResults) -> dict:
    """The comparison figures of one run, as plain numbers (None where not defined)."""
    bwt, routing = results.bwt, results.routing
    first = routing.default if routing and routing.routers else None
    return {"method": results.method, "fae_epe": results.fae.epe, "fae_d1": results.fae.d1,
            "bwt_epe": bwt.epe if bwt else None, "bwt_d1": bwt.d1 if bwt else None,
            "params": results.params.total, "arr": results.arr,
            "routing_accuracy": routing.accuracy if routing else None,
            "routed_fae_epe": first.fae.epe if first else None,
            "seconds": results.seconds.get("total"), "cpu_seconds": results.seconds.get("cpu_total"),
            "steal": results.seconds.get("steal_share"), "scenes": results.scenes,
            "last_epe": results.last_epe, "last_d1": results.last_d1}


def format_value(value, kind: str = "px") -> str:
    """A table cell: ``px`` (3 decimals), ``pct`` / ``acc`` (a share in %, 2 / 1 decimals), ``spx`` /
    ``spct`` (signed), ``int`` (thousands separated), ``s`` (seconds), ``ms``, ``m`` (millions), ``ap`` (AP points, 2 decimals); n/a for
    None and NaN."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return {"px": f"{value:.3f}", "pct": f"{100 * value:.2f}", "spx": f"{value:+.3f}", "spct": f"{100 * value:+.2f}",
            "int": f"{int(round(value)):,}", "s": f"{value:.0f}", "acc": f"{100 * value:.1f}", "ms": f"{value:.1f}",
            "m": f"{value / 1e6:.3f}", "ap": f"{value:.2f}"}[kind]



def _spread(value, std, kind: str) -> str:
    """``mean +- std`` where a row folds several seeds, the value alone otherwise."""
    text = format_value(value, kind)
    if std is None or text == "n/a":
        return text
    return f"{text} ± {format_value(std, {'spx': 'px', 'spct': 'pct'}.get(kind, kind))}"


def markdown_table(rows: list[dict], marks: dict[str, str] | None = None) -> str:
    """The comparison table; rows folded over seeds show mean ± std and a seeds column."""
    kinds = ("px", "pct", "spx", "spct", "int", "acc", "acc", "px", "s", "s")
    keys = ("fae_epe", "fae_d1", "bwt_epe", "bwt_d1", "params", "arr", "routing_accuracy", "routed_fae_epe", "seconds",
            "cpu_seconds")
    seeded = any("n" in r for r in rows)
    columns = COLUMNS + (("seeds",) if seeded else ()) + (("FAE EPE vs best",) if marks is not None else ())
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        std = r.get("std", {})
        cells = [r["method"]] + [_spread(r.get(k), std.get(k), kind) for k, kind in zip(keys, kinds)]
        if seeded:
            cells.append(str(r.get("n", 1)) if "n" in r else "n/a")
        if marks is not None:
            cells.append(marks.get(r["method"], "worse (resolved)") if "n" in r else "n/a")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def per_scene_table(rows: list[dict]) -> str:
    scenes = rows[0]["scenes"]
    lines = ["| method | " + " | ".join(scenes) + " |", "|" + "---|" * (len(scenes) + 1)]
    for r in rows:
        std = r.get("std", {})
        e_std, d_std = std.get("last_epe") or [None] * len(scenes), std.get("last_d1") or [None] * len(scenes)
        cells = [f"{_spread(e, es, 'px')} / {_spread(d, ds, 'pct')}"
                 for e, es, d, ds in zip(r["last_epe"], e_std, r["last_d1"], d_std)]
        lines.append(f"| {r['method']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def verdict_table(verdicts: list[dict]) -> str:
    """Per pair of methods: the mean paired FAE EPE difference, t, p and the verdict."""
    lines = ["| a | b | mean a - b (px) | seeds | t | p | verdict |", "|---|---|---|---|---|---|---|"]
    for v in verdicts:
        t = "n/a" if v["t"] is None else f"{v['t']:+.2f}"
        p = "n/a" if v["p"] is None else f"{v['p']:.3f}"
        diff = "n/a" if v["mean_diff"] is None else f"{v['mean_diff']:+.3f}"
        lines.append(f"| {v['a']} | {v['b']} | {diff} | {len(v['seeds'])} | {t} | {p} | {v['verdict']} |")
    return "\n".join(lines)


def routing_table(results: RunResults) -> str:
    """Per router: accuracy per scene and overall, routed FAE next to the oracle's."""
    routers = results.routing.routers if results.routing else {}
    if not routers:
        return ""
    scenes = results.scenes
    lines = ["| path chosen by | " + " | ".join(scenes) + " | all | FAE EPE (px) | FAE D1 (%) |",
             "|" + "---|" * (len(scenes) + 4),
             "| oracle (true scene) | " + " | ".join("100" for _ in scenes) + " | 100 | "
             f"{format_value(results.fae.epe, 'px')} | {format_value(results.fae.d1, 'pct')} |"]
    for name, r in routers.items():
        cells = " | ".join(format_value(a, "acc") for a in r.per_scene)
        lines.append(f"| {name} | {cells} | {format_value(r.accuracy, 'acc')} | {format_value(r.fae.epe, 'px')} | "
                     f"{format_value(r.fae.d1, 'pct')} |")
    return "\n".join(lines)


DEPTH_COLUMNS = (("rmse", "RMSE (m)", "px"), ("rel", "REL", "px"), ("log10", "log10", "px"),
                 ("delta1", "δ < 1.25 (%)", "pct"), ("delta2", "δ < 1.25² (%)", "pct"), ("delta3", "δ < 1.25³ (%)", "pct"))


DETECTION_COLUMNS = tuple((f"{kind}_{level}", f"{name} {level} (%)", "ap") for kind, name in AP_NAMES.items()
                          for level in ("easy", "moderate", "hard"))
SCORE_COLUMNS = {"depth": DEPTH_COLUMNS, "detection": DETECTION_COLUMNS}
SCORE_TITLES = {"depth": "Depth metrics", "detection": "AP of the first class (KITTI's metric, 40 recall points; "
                                                       "IoU 0.7 for cars, loose 0.5)"}


def score_table(results: list[RunResults], task: str = "depth") -> str:
    """The paper's table of a task's further metrics (monocular depth: RMSE, REL, ...; detection: AP3D and
    AP-BEV per difficulty, its table 8): per method each metric after the last scene, the mean over the
    scenes (mean ± std over a method's seeds)."""
    columns = SCORE_COLUMNS[task]
    methods: dict[str, list[RunResults]] = {}
    for res in results:
        methods.setdefault(res.method, []).append(res)
    lines = ["| method | " + " | ".join(name for _, name, _ in columns) + " | seeds |",
             "|---" * (len(columns) + 2) + "|"]
    for method, runs in methods.items():
        cells = []
        for key, _, kind in columns:
            values = [float(np.nanmean(getattr(r, task)[key][-1])) for r in runs if getattr(r, task)]
            std = float(np.std(values, ddof=1)) if len(values) > 1 else None
            cells.append(_spread(float(np.mean(values)), std, kind) if values else "n/a")
        lines.append(f"| {method} | " + " | ".join(cells) + f" | {len(runs)} |")
    return "\n".join(lines)


def plot_last_rows(rows: list[dict], path: str | os.PathLike, task: str = "stereo") -> None:
    """Grouped bars: each method's EPE per scene after the last scene."""
    plt = pyplot()
    scenes = rows[0]["scenes"]
    width = 0.8 / max(1, len(rows))
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(scenes), 3.6))
    x = np.arange(len(scenes))
    for k, r in enumerate(rows):
        values = [np.nan if v is None else v for v in r["last_epe"]]
        std = (r.get("std") or {}).get("last_epe")
        errors = None if std is None else [0.0 if v is None else v for v in std]
        ax.bar(x + (k - (len(rows) - 1) / 2) * width, values, width, yerr=errors, capsize=2, label=r["method"])
    ax.set_xticks(x, scenes)
    ax.set_ylabel(relabel("EPE after the last scene (px)", task)
                  + (" (mean ± std over seeds)" if any("std" in r for r in rows) else ""))
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    save_figure(fig, path)


def plot_fae_per_seed(rows: list[dict], path: str | os.PathLike, task: str = "stereo") -> None:
    """Each method's FAE EPE at every seed (dots, joined per seed) beside its mean (bar)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(1.5 + 1.1 * len(rows), 3.6))
    seeds = sorted({s for r in rows for s in (r.get("per_seed") or {}).get("fae_epe", {})})
    for k, r in enumerate(rows):
        ax.bar(k, r["fae_epe"] if r["fae_epe"] is not None else np.nan, 0.6, color="0.85")
    for seed in seeds:
        values = [(r.get("per_seed") or {}).get("fae_epe", {}).get(seed) for r in rows]
        ax.plot(range(len(rows)), [np.nan if v is None else v for v in values], "o-", lw=0.8, ms=4,
                label=f"seed {seed}")
    ax.set_xticks(range(len(rows)), [r["method"] for r in rows], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(relabel("FAE EPE (px)", task))
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)


def plot_matrices(results: list[RunResults], path: str | os.PathLike) -> None:
    """One heatmap per run: EPE on test scene j (columns) after learning scene i (rows)."""
    plt = pyplot()
    n = len(results)
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 3.0 * rows), squeeze=False)
    finite = [v for r in results for row in r.epe for v in row if v is not None and not math.isnan(v)]
    vmax = max(finite) if finite else 1.0
    for ax, res in zip(axes.flat, results):
        m = np.array(res.epe, dtype=float)
        im = ax.imshow(m, cmap="magma_r", vmin=0, vmax=vmax)
        scenes = res.scenes
        ax.set_xticks(range(len(scenes)), scenes, rotation=45, fontsize=7)
        ax.set_yticks(range(len(scenes)), scenes, fontsize=7)
        ax.set_title(res.method, fontsize=9)
        for i in range(m.shape[0]):
            for j in range(m.shape[1]):
                if not math.isnan(m[i, j]):
                    ax.text(j, i, f"{m[i, j]:.2f}", ha="center", va="center", fontsize=6,
                            color="white" if m[i, j] > 0.6 * vmax else "black")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.colorbar(im, ax=axes, shrink=0.8, label=relabel("EPE (px)", results[0].task))
    save_figure(fig, path)


def load_results(run_dir: str | os.PathLike) -> RunResults:
    return RunResults.read(run_dir)


def write_report(run_dir: str | os.PathLike) -> Path:
    """``report.md``, ``matrix.png`` and ``last_row.png`` beside a run's ``results.json``."""
    run_dir = Path(run_dir)
    results = load_results(run_dir)
    row = method_row(results)
    routing = routing_table(results)
    text = (f"# {results.method} on {results.benchmark} ({results.preset})\n\n{markdown_table([row])}\n\n"
            + "".join(f"## {SCORE_TITLES[t]} after the last scene\n\n{score_table([results], t)}\n\n"
                      for t in SCORE_COLUMNS if getattr(results, t))
            + f"## Error after the last scene (EPE px / D1 %)\n\n{per_scene_table([row])}\n\n"
            + (f"## Routing accuracy (%) on the test splits\n\n{routing}\n\n" if routing else "")
            + f"## Error matrix\n\n```\n{format_results(results)}\n```\n\n![matrix](matrix.png)\n"
            "![last row](last_row.png)\n")
    text = relabel(text, results.task)
    plot_matrices([results], run_dir / "matrix.png")
    plot_last_rows([row], run_dir / "last_row.png", results.task)
    if plot_search(run_dir, run_dir / "search.png"):
        text += "\n## Search probabilities\n\n![search](search.png)\n"
    guard = guard_table(run_dir)
    if guard:
        text += ("\n## Base guard\n\nA derived genotype replaces the base one only where it validates better after "
                 f"the same short training (docs/design.md, \"Cell search\"):\n\n{relabel(guard, results.task)}\n")
    write_text(run_dir / "report.md", text)
    return run_dir / "report.md"


def _time_note(rows: list[dict]) -> str:
    """How to read the two time columns, with the host's steal share per run where it was measured."""
    steal = [f"{r['method']} {100 * r['steal']:.0f} %" for r in rows if r.get("steal") is not None]
    note = ("CPU time: the run process's CPU seconds over all its threads; wall time also grows with the "
            "time the host gave our cores to other guests (steal)")
    return note + (f", which was: {', '.join(steal)} of the cores' time." if steal else ".")


def _mean_matrices(results: list[RunResults], groups: dict[str, list[int]]) -> list[RunResults]:
    """Per label: its error matrix, averaged over its seeds."""
    return [results[idx[0]].replace(method=label,
                                    epe=np.mean([np.array(results[i].epe, dtype=float) for i in idx], axis=0).tolist())
            for label, idx in groups.items()]


def fold_results(results: list[RunResults], default_seed: int = 0) -> tuple[list[dict], dict]:
    """Comparison rows, one per method label with its seeds folded, and the FAE EPE verdicts."""
    labels = [r.method for r in results]
    seeds = [default_seed if r.seed is None else r.seed for r in results]
    groups = group(labels, seeds)
    rows = [fold([method_row(results[i]) for i in idx], [seeds[i] for i in idx]) for idx in groups.values()]
    per_seed = {r["method"]: r["per_seed"]["fae_epe"] for r in rows}
    best, ties = best_and_ties(per_seed)
    stats = {"rule": "paired two-sided t-test over shared seeds on FAE EPE, resolved at p < 0.05",
             "pairs": pair_verdicts(per_seed), "best": best, "not_resolved_from_best": ties}
    return rows, {**stats, "groups": groups}


def write_comparison(out: str | os.PathLike, results: list[RunResults], sgbm: dict | None, meta: dict) -> Path:
    """``comparison.md``, ``comparison.json``, ``last_row.png``, ``fae_per_seed.png`` and ``matrices.png``.

    Runs of one method at several seeds fold into one row of means with their standard deviation;
    every pair of methods gets the verdict of :mod:`ragstereo.core.stats` on its FAE EPE.
    """
    out = Path(out)
    rows, stats = fold_results(results)  # every caller's results carry their seed
    groups = stats.pop("groups")
    marks = {stats["best"]: "best", **{m: "not resolved" for m in stats["not_resolved_from_best"]}}
    if sgbm is not None:
        rows.append({"method": "sgbm (classical)", "fae_epe": sgbm["fae"]["epe"], "fae_d1": sgbm["fae"]["d1"],
                     "bwt_epe": None, "bwt_d1": None, "params": 0, "arr": None, "routing_accuracy": None,
                     "routed_fae_epe": None, "seconds": sgbm["seconds"], "scenes": sgbm["scenes"],
                     "last_epe": sgbm["epe"], "last_d1": sgbm["d1"]})
    task = results[0].task if results else "stereo"
    write_text(out / "comparison.json", json.dumps({**meta, "rows": rows, "statistics": stats}, indent=2))
    seeds = sorted({seed for r in rows for seed in r.get("seeds", [])})
    text = (f"# Comparison on {meta['benchmark']} ({meta['preset']} preset, {meta.get('supervision', 'supervised')}, "
            f"seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds)) or meta.get('seed')})\n\n"
            f"{markdown_table(rows, marks)}\n\n"
            + (f"{SCORE_TITLES[task]} after the last scene, means over the scenes (and seeds):\n\n"
               f"{score_table(results, task)}\n\n" if task in SCORE_COLUMNS else "")
            + "FAE: mean error over all scenes after the last one; BWT: mean change of "
            "the error on earlier scenes from just after learning them to the end (positive = forgetting); "
            "n/a where a method is not continual or has no router. Routed FAE: with the path the method's "
            "router chose instead of the true scene's. Several seeds: mean ± sample standard deviation over "
            "them. " + _time_note(rows)
            + f"\n\n## Which differences hold (FAE EPE)\n\n{verdict_table(stats['pairs'])}\n\n"
            f"Rule: {stats['rule']}; the same seed means the same rendered data, so runs pair by seed. "
            "FAE EPE vs best: the lowest mean is best; a method is \"not resolved\" from it when their difference "
            "is not resolved, \"worse (resolved)\" when it is.\n\n"
            "![FAE per seed](fae_per_seed.png)\n\n## Error after the last scene (EPE px / D1 %)\n\n"
            f"{per_scene_table(rows)}\n\n![last row](last_row.png)\n\n![matrices](matrices.png)\n")
    text = relabel(text, task)
    plot_last_rows(rows, out / "last_row.png", task)
    plot_fae_per_seed([r for r in rows if "per_seed" in r], out / "fae_per_seed.png", task)
    plot_matrices(_mean_matrices(results, groups), out / "matrices.png")
    if plot_pareto(rows, out / "pareto.png", relabel("FAE EPE (px)", task)):
        text += "\n## Error against size\n\n![FAE against parameters](pareto.png)\n"
    write_text(out / "comparison.md", text)
    return out / "comparison.md"


def _seed(results: RunResults, run_dir: Path):
    """A run's seed (runs written before results.json held it: from its config.yaml)."""
    if results.seed is not None:
        return results.seed
    import yaml

    config = run_dir / "config.yaml"
    return yaml.safe_load(config.read_text()).get("seed", "?") if config.is_file() else "?"


def _run_label(run_dir: Path) -> str:
    """A run folder's name for the table; a ``seed<k>`` folder is named after its parent."""
    run_dir = run_dir.resolve()
    return run_dir.parent.name if run_dir.name.startswith("seed") and run_dir.name[4:].isdigit() else run_dir.name


def compare_runs(run_dirs: list[str | os.PathLike], out: str | os.PathLike) -> Path:
    """The comparison of ``write_comparison`` over finished runs of one benchmark, for ablations and
    seed studies: runs of one method that differ only by seed fold into one row; where a method
    repeats at one seed (an ablation), rows are named after the run folder (a ``seed<k>`` folder
    after its parent)."""
    run_dirs = [Path(d) for d in run_dirs]
    results = [load_results(d) for d in run_dirs]
    if any(r.setting() != results[0].setting() for r in results):
        raise ValueError("the runs differ in benchmark, preset, scenes or supervision: "
                         + "; ".join(f"{d}: {r.setting()}" for d, r in zip(run_dirs, results)))
    seeds = [_seed(r, d) for r, d in zip(results, run_dirs)]
    methods = [r.method for r in results]
    pairs = list(zip(methods, seeds))
    labels = methods if len(set(pairs)) == len(pairs) else [_run_label(d) for d in run_dirs]
    if len(set(zip(labels, seeds))) < len(labels):
        raise ValueError(f"two runs share the folder name, method and seed ({labels}); rename a folder")
    meta = {"benchmark": results[0].benchmark, "preset": results[0].preset,
            "seed": seeds[0] if len(set(seeds)) == 1 else ", ".join(map(str, sorted(set(seeds), key=str))),
            "methods": list(dict.fromkeys(labels)),
            "supervision": results[0].supervision, "runs": [str(d) for d in run_dirs]}
    Path(out).mkdir(parents=True, exist_ok=True)
    return write_comparison(out, [r.replace(method=name, seed=seed) for r, name, seed in zip(results, labels, seeds)],
                            None, meta)
