"""The multinomial update shared by the cell search and the network growth (MdeNAS, eq. 6-7).

Each choice point (an edge of a cell, or a layer of the network) holds, per candidate, a
probability ``p``, an iteration record ``count`` (for growth it starts at ``c0`` for old units)
and a validation score. After a sampled candidate set m* was validated with score s, every
sampled candidate gets ``count += 1`` and its score is updated; then every candidate (or only
the sampled one, ``update="sampled"``) moves by ``alpha * delta`` and the vector is renormalised.

Three readings are switches, so their difference can be measured (docs/design.md, "Cell search"):

- ``estimator``: ``"mean"`` (default) keeps each candidate's running mean score over its
  visits; ``"latest"`` overwrites it with the last one, as the MdeNAS reference does. The latest
  score of a candidate is one noisy sample of a supernet that changes between epochs, so the
  comparison cannot accumulate evidence.
- ``ranking``: ``"mean"`` (default) gives candidate j ``delta_j = #{k: s_j > s_k} - #{k: s_j < s_k}``
  over the candidates visited at least once; ``"dominance"`` is MdeNAS's count-aware rule
  ``#{k: count_j < count_k and s_j > s_k} - #{k: count_j > count_k and s_j < s_k}`` (a candidate
  gains for every one it beats with fewer iterations), which growth uses so that the prior
  record ``c0`` of old units keeps its meaning.
- ``rule``: ``"additive"`` (default) keeps probabilities additive, clamped at ``floor`` and
  renormalised to sum 1, as the MdeNAS reference does (and this project); ``"softmax"`` replaces
  the vector by ``softmax(p)`` after each update, as the paper's equation 7 is written and as the
  RAG reference code does. Applied to probabilities,
  that softmax pulls every vector back to uniform (two candidates: it roughly halves the gap at
  each update), so with alpha 0.01 no probability leaves 0.5 +- 0.005.

With the defaults, on a simulated supernet whose score rises with the share of conv edges
(``benchmarks/bench_search_simulation.py``), conv ends most probable on about 15 of 18 choice
points after 30 single-sample epochs; the reference's reading reaches about 10.
"""

from __future__ import annotations

from typing import Sequence

import torch

RULES = ("additive", "softmax")
ESTIMATORS = ("mean", "latest")
RANKINGS = ("mean", "dominance")
UPDATES = ("all", "sampled")


def _check(name: str, value: str, known: tuple[str, ...]) -> None:
    if value not in known:
        raise ValueError(f"{name} must be one of {known}, got {value!r}")


class MultinomialSearch:
    def __init__(self, num_candidates: Sequence[int], generator: torch.Generator, alpha: float = 0.01,
                 probs: Sequence[Sequence[float]] | None = None, counts: Sequence[Sequence[float]] | None = None,
                 update: str = "all", rule: str = "additive", estimator: str = "mean", ranking: str = "mean",
                 floor: float = 1e-3):
        for name, value, known in (("update", update, UPDATES), ("rule", rule, RULES),
                                   ("estimator", estimator, ESTIMATORS), ("ranking", ranking, RANKINGS)):
            _check(name, value, known)
        if any(n < 1 for n in num_candidates):
            raise ValueError("every choice point needs at least one candidate")
        if not alpha > 0:
            raise ValueError(f"alpha must be positive, got {alpha}")
        self.alpha, self.update_mode, self.generator = alpha, update, generator
        self.rule, self.estimator, self.ranking, self.floor = rule, estimator, ranking, floor
        n = list(num_candidates)
        self.probs = [torch.tensor(p, dtype=torch.float64) for p in probs] if probs else \
            [torch.full((k,), 1.0 / k, dtype=torch.float64) for k in n]
        self.counts = [torch.tensor(c, dtype=torch.float64) for c in counts] if counts else \
            [torch.zeros(k, dtype=torch.float64) for k in n]
        self.scores = [torch.zeros(k, dtype=torch.float64) for k in n]
        self.visits = [torch.zeros(k, dtype=torch.float64) for k in n]  # samples seen in this search
        self.sums = [torch.zeros(k, dtype=torch.float64) for k in n]
        for p, c, k in zip(self.probs, self.counts, n):
            if p.numel() != k or c.numel() != k:
                raise ValueError("probs and counts need one entry per candidate")

    def __len__(self) -> int:
        return len(self.probs)

    def sample(self, uniform: bool = False) -> list[int]:
        """One candidate index per choice point, drawn from its probabilities (or uniformly)."""
        return [int(torch.multinomial(torch.ones_like(p).float() if uniform else p.float(), 1,
                                      generator=self.generator)) for p in self.probs]

    @staticmethod
    def dominance(counts: torch.Tensor, scores: torch.Tensor) -> torch.Tensor:
        """Per candidate j: #candidates it dominates minus #candidates dominating it."""
        c_j, c_k = counts[:, None], counts[None, :]
        s_j, s_k = scores[:, None], scores[None, :]
        wins = ((c_j < c_k) & (s_j > s_k)).sum(1)
        losses = ((c_j > c_k) & (s_j < s_k)).sum(1)
        return (wins - losses).to(torch.float64)

    @staticmethod
    def rank_delta(visits: torch.Tensor, scores: torch.Tensor) -> torch.Tensor:
        """Per candidate j: #visited candidates it beats minus #visited candidates beating it."""
        seen = (visits[:, None] > 0) & (visits[None, :] > 0)
        s_j, s_k = scores[:, None], scores[None, :]
        return (((s_j > s_k) & seen).sum(1) - ((s_j < s_k) & seen).sum(1)).to(torch.float64)

    def update(self, sampled: Sequence[int], score: float, active: Sequence[bool] | None = None) -> None:
        """Record ``score`` for the sampled candidates and move the probabilities; with ``active``, only
        at the choice points it marks (the others did not run in the sample)."""
        if len(sampled) != len(self.probs) or (active is not None and len(active) != len(self.probs)):
            raise ValueError(f"expected one sampled candidate per choice point ({len(self.probs)})")
        for k, j in enumerate(sampled):
            if active is not None and not active[k]:
                continue
            p, c, s = self.probs[k], self.counts[k], self.scores[k]
            c[j] += 1
            self.visits[k][j] += 1
            self.sums[k][j] += score
            s[j] = score if self.estimator == "latest" else self.sums[k][j] / self.visits[k][j]
            delta = self.dominance(c, s) if self.ranking == "dominance" else self.rank_delta(self.visits[k], s)
            if self.update_mode == "sampled":
                p[j] += self.alpha * delta[j]
            else:
                p += self.alpha * delta
            if self.rule == "softmax":
                p.copy_(torch.softmax(p, dim=0))
            else:
                p.clamp_(min=self.floor)
                p.div_(p.sum())

    def best(self) -> list[int]:
        """The most probable candidate of each choice point (ties: the lowest index)."""
        return [int(torch.argmax(p)) for p in self.probs]

    def state_dict(self) -> dict:
        return {"probs": [p.tolist() for p in self.probs], "counts": [c.tolist() for c in self.counts],
                "scores": [s.tolist() for s in self.scores], "visits": [v.tolist() for v in self.visits],
                "sums": [s.tolist() for s in self.sums], "alpha": self.alpha, "update": self.update_mode,
                "rule": self.rule, "estimator": self.estimator, "ranking": self.ranking, "floor": self.floor,
                "generator": self.generator.get_state().tolist()}

    def load_state_dict(self, state: dict) -> None:
        tensors = lambda key: [torch.tensor(v, dtype=torch.float64) for v in state[key]]
        self.probs, self.counts, self.scores = tensors("probs"), tensors("counts"), tensors("scores")
        # logs written before the mean estimator existed hold no visits or sums
        self.visits = tensors("visits") if "visits" in state else [torch.zeros_like(p) for p in self.probs]
        self.sums = tensors("sums") if "sums" in state else [torch.zeros_like(p) for p in self.probs]
        self.alpha, self.update_mode = state["alpha"], state["update"]
        self.rule = state.get("rule", "softmax")
        self.estimator = state.get("estimator", "latest")
        self.ranking = state.get("ranking", "dominance")
        self.floor = state.get("floor", 1e-3)
        self.generator.set_state(torch.tensor(state["generator"], dtype=torch.uint8))
