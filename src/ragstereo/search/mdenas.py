"""The multinomial update shared by the cell search and the network growth (MdeNAS, eq. 6-7).

Each choice point (an edge of a cell, or a layer of the network) holds, per candidate, a
probability ``p``, the latest validation score ``delta`` and an iteration record ``count``.
After a sampled candidate set m* was trained and validated with score s, every sampled candidate
gets ``count += 1`` and ``delta = s`` (the latest result overwrites, as in the reference). Then
a candidate j moves by

    alpha * (#{k: count_j < count_k and delta_j > delta_k} - #{k: count_j > count_k and delta_j < delta_k})

(it gains for every candidate it beats with fewer iterations, and loses for every candidate that
beats it with fewer), and the vector is renormalised with a softmax, as the paper's equation 7
says (MdeNAS's own code shifts and renormalises instead). By default only the sampled candidate
moves, as equation 7 is written; ``update="all"`` moves every candidate, as MdeNAS's reference does.
"""

from __future__ import annotations

from typing import Sequence

import torch


class MultinomialSearch:
    def __init__(self, num_candidates: Sequence[int], generator: torch.Generator, alpha: float = 0.01,
                 probs: Sequence[Sequence[float]] | None = None, counts: Sequence[Sequence[float]] | None = None,
                 update: str = "sampled"):
        if update not in ("sampled", "all"):
            raise ValueError("update must be 'sampled' or 'all'")
        if any(n < 1 for n in num_candidates):
            raise ValueError("every choice point needs at least one candidate")
        self.alpha, self.update_mode, self.generator = alpha, update, generator
        n = list(num_candidates)
        self.probs = [torch.tensor(p, dtype=torch.float64) for p in probs] if probs else \
            [torch.full((k,), 1.0 / k, dtype=torch.float64) for k in n]
        self.counts = [torch.tensor(c, dtype=torch.float64) for c in counts] if counts else \
            [torch.zeros(k, dtype=torch.float64) for k in n]
        self.scores = [torch.zeros(k, dtype=torch.float64) for k in n]
        for p, c, k in zip(self.probs, self.counts, n):
            if p.numel() != k or c.numel() != k:
                raise ValueError("probs and counts need one entry per candidate")

    def __len__(self) -> int:
        return len(self.probs)

    def sample(self) -> list[int]:
        """One candidate index per choice point, drawn from its probabilities."""
        return [int(torch.multinomial(p.float(), 1, generator=self.generator)) for p in self.probs]

    @staticmethod
    def dominance(counts: torch.Tensor, scores: torch.Tensor) -> torch.Tensor:
        """Per candidate j: #candidates it dominates minus #candidates dominating it."""
        c_j, c_k = counts[:, None], counts[None, :]
        s_j, s_k = scores[:, None], scores[None, :]
        wins = ((c_j < c_k) & (s_j > s_k)).sum(1)
        losses = ((c_j > c_k) & (s_j < s_k)).sum(1)
        return (wins - losses).to(torch.float64)

    def update(self, sampled: Sequence[int], score: float) -> None:
        """Record ``score`` for the sampled candidates and move the probabilities (eq. 7)."""
        if len(sampled) != len(self.probs):
            raise ValueError(f"expected one sampled candidate per choice point ({len(self.probs)})")
        for p, c, s, j in zip(self.probs, self.counts, self.scores, sampled):
            c[j] += 1
            s[j] = score
            delta = self.dominance(c, s)
            if self.update_mode == "sampled":
                p[j] += self.alpha * delta[j]
            else:
                p += self.alpha * delta
            p.copy_(torch.softmax(p, dim=0))

    def best(self) -> list[int]:
        """The most probable candidate of each choice point (ties: the lowest index)."""
        return [int(torch.argmax(p)) for p in self.probs]

    def state_dict(self) -> dict:
        return {"probs": [p.tolist() for p in self.probs], "counts": [c.tolist() for c in self.counts],
                "scores": [s.tolist() for s in self.scores], "alpha": self.alpha, "update": self.update_mode,
                "generator": self.generator.get_state().tolist()}

    def load_state_dict(self, state: dict) -> None:
        self.probs = [torch.tensor(p, dtype=torch.float64) for p in state["probs"]]
        self.counts = [torch.tensor(c, dtype=torch.float64) for c in state["counts"]]
        self.scores = [torch.tensor(s, dtype=torch.float64) for s in state["scores"]]
        self.alpha, self.update_mode = state["alpha"], state["update"]
        self.generator.set_state(torch.tensor(state["generator"], dtype=torch.uint8))
