"""Statistics of runs repeated over seeds: spread, and which differences between methods hold.

A seed fixes both the rendering of the procedural benchmark and every random draw of training,
so two methods run with the same seed saw the same data: their results pair by seed. The verdict
on a pair of methods is a paired two-sided t-test over their shared seeds on the per-seed
difference of FAE EPE, at level 0.05:

    d_s = FAE_a(s) - FAE_b(s),  t = mean(d) / (std(d) / sqrt(n)),  df = n - 1

"resolved" when p < 0.05; "not resolved" otherwise, also when every d_s is 0 (identical results)
and with fewer than 2 shared seeds (no spread to test against). With 3 seeds only large, consistent
differences resolve: the test is honest about how little 3 runs show.
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

LEVEL = 0.05


def summary(values: Sequence[float]) -> dict:
    """Mean, sample standard deviation (None for one value) and count of the finite ``values``."""
    finite = [float(v) for v in values if v is not None and math.isfinite(v)]
    n = len(finite)
    if n == 0:
        return {"mean": None, "std": None, "n": 0}
    mean = sum(finite) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in finite) / (n - 1)) if n > 1 else None
    return {"mean": mean, "std": std, "n": n}


def mean(values: Sequence[float]) -> float | None:
    """The mean of the finite ``values`` (None, NaN and inf left out); None if there is none."""
    return summary(values)["mean"]


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the regularised incomplete beta function (modified Lentz)."""
    tiny, qab, qap, qam = 1e-300, a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        m2 = 2 * m
        for num in (m * (b - m) * x / ((qam + m2) * (a + m2)), -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def incomplete_beta(a: float, b: float, x: float) -> float:
    """The regularised incomplete beta function I_x(a, b)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_two_sided_p(t: float, df: int) -> float:
    """P(|T| >= |t|) for Student's t with ``df`` degrees of freedom."""
    if math.isinf(t):
        return 0.0
    return incomplete_beta(df / 2.0, 0.5, df / (df + t * t))


def paired_t(a: Sequence[float], b: Sequence[float]) -> dict:
    """Paired t-test of ``a - b`` (same length, paired by position)."""
    if len(a) != len(b):
        raise ValueError("paired samples need the same length")
    d = [x - y for x, y in zip(a, b)]
    n = len(d)
    out = {"n": n, "mean_diff": sum(d) / n if n else None, "t": None, "df": n - 1, "p": None}
    if n < 2:
        return out
    s = summary(d)
    if s["std"] == 0.0:
        out.update(t=0.0 if s["mean"] == 0 else math.copysign(math.inf, s["mean"]),
                   p=1.0 if s["mean"] == 0 else 0.0)
        return out
    t = s["mean"] / (s["std"] / math.sqrt(n))
    out.update(t=t, p=t_two_sided_p(t, n - 1))
    return out


def verdict(a: Mapping[int, float], b: Mapping[int, float], level: float = LEVEL) -> dict:
    """The verdict on two methods' per-seed figures (``{seed: value}``), paired over shared seeds."""
    seeds = sorted(set(a) & set(b))
    test = paired_t([a[s] for s in seeds], [b[s] for s in seeds])
    resolved = test["p"] is not None and test["p"] < level
    return {**test, "seeds": seeds, "resolved": resolved,
            "verdict": "resolved" if resolved else ("not resolved" if len(seeds) > 1 else "not resolved (one seed)")}


def pair_verdicts(per_seed: Mapping[str, Mapping[int, float]], level: float = LEVEL) -> list[dict]:
    """Every pair of methods (in the given order), with ``a - b`` their mean paired difference."""
    names = list(per_seed)
    return [{"a": x, "b": y, **verdict(per_seed[x], per_seed[y], level)}
            for i, x in enumerate(names) for y in names[i + 1:]]


def best_and_ties(per_seed: Mapping[str, Mapping[int, float]], level: float = LEVEL) -> tuple[str, list[str]]:
    """The method of lowest mean (an error) and the methods not resolved from it."""
    means = {m: summary(list(v.values()))["mean"] for m, v in per_seed.items()}
    best = min((m for m in means if means[m] is not None), key=lambda m: means[m])
    ties = [m for m in per_seed if m != best and not verdict(per_seed[best], per_seed[m], level)["resolved"]]
    return best, ties
