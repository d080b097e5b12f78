"""``RunResults``: the ``results.json`` of a continual run as a typed document (docs/design.md).

The runner builds one (:func:`ragstereo.continual.runner.summarise`) and writes it; the report and
the comparison read it back with :meth:`RunResults.read`, which refuses a file that is not one,
naming what is wrong. Matrices are errors: row i after learning scene i, column j the test split
of scene j (NaN where not evaluated); D1 is a share in [0, 1]. The JSON has the same keys in the
same order as the dataclass fields, so a round trip gives the file back byte for byte.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from ragstereo.core.files import write_text


@dataclass(frozen=True)
class Errors:
    epe: float
    d1: float | None


@dataclass(frozen=True)
class Params:
    total: int
    per_scene: list[int]   # parameters of each scene's path
    reused: list[int]      # of which come from units of earlier scenes


@dataclass(frozen=True)
class RouterResult:
    """One router's choice of path on the test splits after the last scene, and the errors it gives."""

    accuracy: float
    per_scene: list[float]
    confusion: list[list[int]]
    epe: list[list[float]]
    d1: list[list[float]]
    fae: Errors


@dataclass(frozen=True)
class Routing:
    """Every router's result; ``accuracy`` and ``confusion`` on top are the default router's (first)."""

    accuracy: float
    confusion: list[list[int]]
    routers: dict[str, RouterResult]

    @property
    def default(self) -> RouterResult:
        return next(iter(self.routers.values()))


@dataclass(frozen=True)
class RunResults:
    benchmark: str
    method: str
    preset: str
    scenes: list[str]
    epe: list[list[float]]
    d1: list[list[float]]
    fae: Errors                    # final average error: mean of the last row
    bwt: Errors | None             # backward transfer; None for a method that saw every scene at once
    arr: float                     # average reuse rate
    params: Params
    routing: Routing | None
    seconds: dict = field(default_factory=dict)  # per-scene learn/evaluate/cpu/steal lists and the totals
    supervision: str = "supervised"
    seed: int | None = None
    environment: dict | None = None
    task: str = "stereo"           # depth: ``epe`` holds RMSE (m), ``d1`` 1 - delta1 (a share)
    depth: dict | None = None      # depth: a matrix per metric (rmse, rel, log10, delta1, delta2, delta3)
    detection: dict | None = None  # detection: a matrix per metric (ap3d_easy, ..., apbev_loose_hard; in %)
    metric: dict | None = None     # what ``epe`` and ``d1`` hold, in words (the task's; None in files written
                                   # before results named it: EPE (px) and D1 for stereo, as relabel reads)

    def replace(self, **changes) -> "RunResults":
        return replace(self, **changes)

    @property
    def last_epe(self) -> list[float | None]:
        """EPE per scene after the last scene (None where not evaluated)."""
        return _nan_to_none(self.epe[-1])

    @property
    def last_d1(self) -> list[float | None]:
        return _nan_to_none(self.d1[-1])

    def setting(self) -> tuple:
        """What runs must share to be compared: benchmark, preset, scenes, supervision and task."""
        return self.benchmark, self.preset, self.scenes, self.supervision, self.task

    def to_dict(self) -> dict:
        return asdict(self)

    def write(self, path: str | os.PathLike) -> None:
        """Write atomically (a temporary beside ``path``, then a rename)."""
        write_text(path, json.dumps(self.to_dict(), indent=2))

    @classmethod
    def from_dict(cls, data: dict, where: str = "results") -> "RunResults":
        if not isinstance(data, dict):
            raise ValueError(f"{where}: not a results file (a JSON object is expected)")
        missing = [k for k in REQUIRED if k not in data]
        if missing:
            raise ValueError(f"{where}: not a results file (no {', '.join(missing)})")
        try:
            scenes = [str(s) for s in _list(data["scenes"], "scenes")]
            n = len(scenes)
            values = dict(data)
            values.update(scenes=scenes, epe=_matrix(data["epe"], n, "epe"), d1=_matrix(data["d1"], n, "d1"),
                          fae=_errors(data["fae"], "fae"),
                          bwt=None if data.get("bwt") is None else _errors(data["bwt"], "bwt"),
                          arr=float(data.get("arr", math.nan)), params=_params(data["params"]),
                          routing=None if data.get("routing") is None else _routing(data["routing"], n),
                          seconds=dict(data.get("seconds") or {}), task=str(data.get("task", "stereo")),
                          **{key: None if data.get(key) is None else {
                              str(k): _matrix(v, n, f"{key} {k}") for k, v in data[key].items()}
                             for key in ("depth", "detection")},
                          metric=None if data.get("metric") is None else {str(k): str(v) for k, v in
                                                                         dict(data["metric"]).items()})
            unknown = sorted(set(values) - FIELDS)
            if unknown:
                raise ValueError(f"unknown key {unknown[0]!r}")
            return cls(**values)
        except (TypeError, ValueError, KeyError, AttributeError) as exc:
            raise ValueError(f"{where}: not a results file ({exc})") from None

    @classmethod
    def read(cls, run_dir: str | os.PathLike) -> "RunResults":
        """The results of a finished run folder; a clear error when there are none or they are malformed."""
        path = Path(run_dir) / "results.json"
        if not path.is_file():
            raise FileNotFoundError(f"{run_dir}: no results.json (is the run finished?)")
        try:
            data = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path}: not a results file ({exc})") from None
        return cls.from_dict(data, str(path))


_WORDS = {"depth": ((r"\bEPE\b", "RMSE"), (r"\bpx\b", "m"), (r"\bD1\b", "bad-δ1")),
          "detection": ((r"\bEPE\b", "100-AP3D loose"), (r"\bpx\b", "AP points"), (r"\bD1\b", "1-AP-BEV loose"))}


def relabel(text: str, task: str) -> str:
    """Tables and summaries name the error EPE (px) and the bad share D1; for the depth task, whose
    matrices hold RMSE (m) and 1 - delta1, and the detection task (100 - AP3D and 1 - AP-BEV / 100 at
    moderate, loose overlap), the same text with those names."""
    for pattern, word in _WORDS.get(task, ()):
        text = re.sub(pattern, word, text)
    return text


REQUIRED = ("benchmark", "method", "preset", "scenes", "epe", "d1", "fae", "params")
FIELDS = set(RunResults.__dataclass_fields__)


def _nan_to_none(row: list[float]) -> list[float | None]:
    return [None if isinstance(v, float) and math.isnan(v) else v for v in row]


def _list(value, name: str) -> list:
    if not isinstance(value, list):
        raise ValueError(f"{name} must be a list, got {type(value).__name__}")
    return value


def _number(value) -> float:
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"not a number: {value!r}")
    return float(value)


def _matrix(value, n: int, name: str) -> list[list[float]]:
    rows = _list(value, name)
    if len(rows) != n or any(not isinstance(r, list) or len(r) != n for r in rows):
        raise ValueError(f"{name} must be a {n} x {n} matrix (one row and column per scene)")
    return [[_number(v) for v in row] for row in rows]


def _errors(value, name: str) -> Errors:
    if not isinstance(value, dict) or "epe" not in value:
        raise ValueError(f"{name} must hold epe and d1")
    d1 = value.get("d1")
    return Errors(_number(value["epe"]), None if d1 is None else _number(d1))


def _params(value) -> Params:
    if not isinstance(value, dict) or "total" not in value:
        raise ValueError("params must hold total, per_scene and reused")
    return Params(int(value["total"]), [int(v) for v in _list(value.get("per_scene", []), "params.per_scene")],
                  [int(v) for v in _list(value.get("reused", []), "params.reused")])


def _routing(value, n: int) -> Routing:
    if not isinstance(value, dict):
        raise ValueError("routing must be an object")
    routers = {}
    for name, r in (value.get("routers") or {}).items():
        routers[str(name)] = RouterResult(_number(r["accuracy"]), [_number(v) for v in _list(r["per_scene"], "per_scene")],
                                          [[int(v) for v in row] for row in _list(r["confusion"], "confusion")],
                                          _matrix(r["epe"], n, f"routing {name} epe"),
                                          _matrix(r["d1"], n, f"routing {name} d1"), _errors(r["fae"], "routing fae"))
    return Routing(_number(value.get("accuracy")), [[int(v) for v in row] for row in value.get("confusion") or []],
                   routers)


def _cpu_note(seconds: dict) -> str:
    if seconds.get("cpu_total") is None:
        return ""
    steal = seconds.get("steal_share")
    return f" (CPU {seconds['cpu_total']:.0f} s" + (f", host steal {100 * steal:.0f} %)" if steal is not None else ")")


def format_results(results: RunResults) -> str:
    """The per-scene table (rows: after learning scene i; columns: test scene j) and the summary."""
    scenes = results.scenes
    width = max(14, max(len(s) for s in scenes) + 2)
    lines = [f"{results.method} on {results.benchmark} ({results.preset}): EPE px / D1 %",
             "after".ljust(width) + "".join(s.rjust(width) for s in scenes)]
    for i, name in enumerate(scenes):
        cells = []
        for j in range(len(scenes)):
            e, d = results.epe[i][j], results.d1[i][j]
            cells.append(("" if math.isnan(e) else f"{e:.3f}/{100 * d:.1f}").rjust(width))
        lines.append(name.ljust(width) + "".join(cells))
    p, bwt = results.params, results.bwt
    bwt_text = f"BWT EPE {bwt.epe:+.3f} px, D1 {100 * bwt.d1:+.2f} %   " if bwt else "BWT n/a (not continual)   "
    lines.append(f"FAE EPE {results.fae.epe:.3f} px, D1 {100 * results.fae.d1:.2f} %   " + bwt_text
                 + f"ARR {100 * results.arr:.1f} %   parameters {p.total:,} (per scene {p.per_scene})   "
                 f"{results.seconds.get('total', math.nan):.0f} s" + _cpu_note(results.seconds))
    for name, r in (results.routing.routers if results.routing else {}).items():
        lines.append(f"routed by {name}: accuracy {100 * r.accuracy:.1f} % (per scene "
                     + ", ".join(f"{s} {100 * a:.0f} %" for s, a in zip(scenes, r.per_scene))
                     + f"); FAE EPE {r.fae.epe:.3f} px, D1 {100 * r.fae.d1:.2f} %")
    if results.detection:
        lines.append(detection_summary(results))
    return relabel("\n".join(lines), results.task)


def final_scores(results: RunResults, key: str) -> float:
    """The mean over scenes of the last row of a further score's matrix (``results.depth`` or
    ``results.detection``), NaN-free scenes only."""
    row = (results.detection or results.depth or {}).get(key, [[]])[-1]
    values = [v for v in row if not math.isnan(v)]
    return sum(values) / len(values) if values else math.nan


AP_NAMES = {"ap3d": "AP3D", "apbev": "AP-BEV", "ap3d_loose": "AP3D loose", "apbev_loose": "AP-BEV loose"}
"""What tables call the detection matrices, by their keys' prefix (``tasks.detection.AP_KINDS`` makes them;
loose: IoU 0.5 for cars, 0.25 for pedestrians and cyclists)."""


def detection_summary(results: RunResults) -> str:
    """The final models' mean AP3D and AP-BEV per difficulty, the paper's table 8 row, and the loose ones."""
    return "final AP (%): " + "   ".join(
        f"{name} " + " / ".join(f"{final_scores(results, f'{kind}_{d}'):.1f}" for d in ("easy", "moderate", "hard"))
        for kind, name in AP_NAMES.items()) + "   (easy / moderate / hard)"
