"""``Genotype``: the cell structure as plain data, with a JSON round trip.

A cell has two input states (0: the layer before the previous one, 1: the previous layer) and
three intermediate nodes (states 2, 3, 4). Node j takes exactly two of the states 0 .. j+1, each
through one op. A genotype lists, per part (``feature``, ``matching``), per node, the two
``(input_state, op)`` pairs. The order of the pairs carries no meaning.
"""

from __future__ import annotations

import json
import random
from dataclasses import dataclass

from ragstereo.nn.ops import PARTS, op_names

STEPS = 3
Node = tuple[tuple[int, str], tuple[int, str]]


def edges_of_node(node: int) -> range:
    """The states node ``node`` may take as input: 0 .. node + 1."""
    return range(node + 2)


def all_edges(steps: int = STEPS) -> list[tuple[int, int]]:
    """Every (node, input_state) edge of the full cell DAG, in a fixed order."""
    return [(j, i) for j in range(steps) for i in edges_of_node(j)]


@dataclass(frozen=True)
class Genotype:
    feature: tuple[Node, ...]
    matching: tuple[Node, ...]

    def __post_init__(self):
        for part in PARTS:
            nodes = getattr(self, part)
            if len(nodes) != STEPS:
                raise ValueError(f"{part} genotype needs {STEPS} nodes, got {len(nodes)}")
            for j, node in enumerate(nodes):
                if len(node) != 2 or node[0][0] == node[1][0]:
                    raise ValueError(f"{part} node {j} needs two distinct inputs, got {node}")
                for state, op in node:
                    if state not in edges_of_node(j):
                        raise ValueError(f"{part} node {j} cannot take state {state} (allowed 0..{j + 1})")
                    if op not in op_names(part):
                        raise ValueError(f"{part} node {j}: unknown op {op!r}; known: {op_names(part)}")

    def part(self, name: str) -> tuple[Node, ...]:
        return getattr(self, name)

    def to_dict(self) -> dict:
        return {p: [[[s, op] for s, op in node] for node in self.part(p)] for p in PARTS}

    @classmethod
    def from_dict(cls, data: dict) -> "Genotype":
        try:
            parts = {p: tuple(tuple((int(s), str(op)) for s, op in node) for node in data[p]) for p in PARTS}
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"not a genotype: {data!r}") from exc
        return cls(**parts)

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> "Genotype":
        return cls.from_dict(json.loads(text))


def _chain(op: str) -> tuple[Node, ...]:
    # each node reads the two most recent states
    return tuple(((j, op), (j + 1, op)) for j in range(STEPS))


BASE_GENOTYPE = Genotype(feature=_chain("conv"), matching=_chain("conv"))
"""The base genotype of the baselines: every node a conv over the two most recent states."""


def skip_count(genotype: Genotype, part: str) -> int:
    """How many of the part's six edges are skips."""
    return sum(op == "skip" for node in genotype.part(part) for _, op in node)


def random_genotype(rng: random.Random, max_skip: int | None = None) -> Genotype:
    """Two inputs per node drawn uniformly, a uniform op on each; with ``max_skip``, at most that many
    skip edges per cell (the cap a derived genotype has): skips drawn beyond it become convs."""
    parts = {}
    for part in PARTS:
        edges = [[j, i, rng.choice(op_names(part))] for j in range(STEPS)
                 for i in sorted(rng.sample(list(edges_of_node(j)), 2))]
        skipped = [edge for edge in edges if edge[2] == "skip"]
        if max_skip is not None and len(skipped) > max_skip:
            for edge in rng.sample(skipped, len(skipped) - max_skip):
                edge[2] = "conv"
        parts[part] = tuple(tuple((i, op) for jj, i, op in edges if jj == j) for j in range(STEPS))
    return Genotype(**parts)
