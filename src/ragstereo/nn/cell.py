"""Searchable cells: a fixed cell built from a genotype, and the weight-sharing supernet cell.

A cell takes the outputs of the two previous layers, ``s0`` (before the previous) and ``s1``
(previous). ``s1`` is resampled to the cell's level when the network path changes level there
(``scale`` 0.5 down, 2 up), ``s0`` to the size of the resampled ``s1``; a 1x1 conv + BN + ReLU
maps each to the cell's width. Intermediate node j is the sum of its incoming edges, each an op
on an earlier state; the output is the concatenation of the three nodes (3 x width channels).
The supernet cell is the weight pool of every such cell, and runs one of them at a time.

Edges are keyed by ``"<node>_<input>"``, so each op runs on the edge it was chosen for, whatever
order the genotype lists it in.
"""

from __future__ import annotations


import torch
import torch.nn as nn
import torch.nn.functional as F

from ragstereo.nn.genotype import BASE_GENOTYPE, STEPS, Genotype, Node, all_edges
from ragstereo.nn.ops import PART_DIMS, PARTS, ConvBNReLU, make_op, op_names


def edge_key(node: int, state: int) -> str:
    return f"{node}_{state}"


def resample(x: torch.Tensor, size: tuple[int, ...]) -> torch.Tensor:
    """Bilinear / trilinear resampling of the spatial dims to ``size`` (align_corners=False).

    ``F.interpolate`` keeps channels-last volumes channels-last; on them it is 5-10x faster than
    2x average pooling or separable linear upsampling (``benchmarks/bench_network.py``).
    """
    size = tuple(size)
    if tuple(x.shape[2:]) == size:
        return x
    mode = "bilinear" if x.dim() == 4 else "trilinear"
    return F.interpolate(x, size=size, mode=mode, align_corners=False)


def _mapped(pre: ConvBNReLU, x: torch.Tensor, size: tuple[int, ...]) -> torch.Tensor:
    """``pre`` (a 1x1 conv + BN + ReLU) of ``x`` resampled to ``size``. Where that upsamples and the
    BatchNorm folds (inference), the affine 1x1 map runs before the resampling, which commutes with it
    (linear interpolation's weights sum to 1): on the coarse level and at the cell's width rather than
    the input's (3x the previous cell's width), the same function in a fraction of the time."""
    if tuple(x.shape[2:]) == size:
        return pre(x)
    if pre.folds() and all(n >= m for n, m in zip(size, x.shape[2:])):
        return pre.activate(resample(pre.folded_affine(x), size))
    return pre(resample(x, size))


class _CellBase(nn.Module):
    def __init__(self, part: str, c_prev_prev: int, c_prev: int, width: int, scale: float, dims: int | None = None):
        super().__init__()
        dims = dims or PART_DIMS[part]
        self.part, self.width, self.scale, self.dims = part, width, scale, dims
        self.pre0 = ConvBNReLU(c_prev_prev, width, dims, kernel=1)
        self.pre1 = ConvBNReLU(c_prev, width, dims, kernel=1)

    def _inputs(self, s0: torch.Tensor, s1: torch.Tensor) -> list[torch.Tensor]:
        if self.scale != 1:
            # integer arithmetic (ceil of a half, or a multiple), so an exported graph keeps its sizes symbolic
            size = tuple((n + 1) // 2 if self.scale < 1 else n * int(self.scale) for n in s1.shape[2:])
        else:
            size = tuple(s1.shape[2:])
        return [_mapped(self.pre0, s0, size), _mapped(self.pre1, s1, size)]

    def _edge(self, node: int, state: int, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _inputs_of(self, node: int) -> list[int]:
        raise NotImplementedError

    def forward(self, s0: torch.Tensor, s1: torch.Tensor) -> torch.Tensor:
        states = self._inputs(s0, s1)
        for j in range(STEPS):
            first, *rest = (self._edge(j, i, states[i]) for i in self._inputs_of(j))
            for x in rest:  # not sum(): its 0 + first is one more pass over the volume
                first = first + x
            states.append(first)
        return torch.cat(states[2:], dim=1)


class Cell(_CellBase):
    """A cell with the structure of one part of a genotype."""

    def __init__(self, part: str, nodes: tuple[Node, ...], c_prev_prev: int, c_prev: int, width: int,
                 scale: float = 1.0, dims: int | None = None):
        super().__init__(part, c_prev_prev, c_prev, width, scale, dims)
        self.nodes = nodes
        self.edges = nn.ModuleDict({edge_key(j, s): make_op(part, op, width, self.dims)
                                    for j, node in enumerate(nodes) for s, op in node})

    def _inputs_of(self, node: int) -> list[int]:
        return [s for s, _ in self.nodes[node]]

    def _edge(self, node, state, x):
        return self.edges[edge_key(node, state)](x)


class SuperCell(_CellBase):
    """The weight pool of a cell: every edge of the full DAG holds every candidate op, and the cell
    runs one path, a genotype's part (``nodes``): each node sums its two chosen inputs, each through
    the op chosen on that edge. Sampled with a genotype, it computes exactly what the :class:`Cell` of
    that genotype computes with the pool's weights for it (:func:`inherit_weights`).

    :meth:`sample` switches the path in place (weight sharing): nothing is allocated. It starts on
    the base genotype's path.
    """

    def __init__(self, part: str, c_prev_prev: int, c_prev: int, width: int, scale: float = 1.0,
                 dims: int | None = None):
        super().__init__(part, c_prev_prev, c_prev, width, scale, dims)
        self.edges = nn.ModuleDict({edge_key(j, i): nn.ModuleDict({op: make_op(part, op, width, self.dims)
                                                                   for op in op_names(part)})
                                    for j, i in all_edges()})
        self.nodes: tuple[Node, ...] = BASE_GENOTYPE.part(part)

    def sample(self, nodes: tuple[Node, ...]) -> None:
        """Run the path of a genotype's part: per node, its two ``(input_state, op)`` pairs."""
        Genotype(**{p: nodes if p == self.part else BASE_GENOTYPE.part(p) for p in PARTS})  # validates
        self.nodes = tuple(tuple(node) for node in nodes)

    def _inputs_of(self, node: int) -> list[int]:
        return [s for s, _ in self.nodes[node]]

    def _edge(self, node, state, x):
        op = dict(self.nodes[node])[state]
        return self.edges[edge_key(node, state)][op](x)

    def active(self) -> list[nn.Module]:
        """The modules the sampled path runs (the input maps and each kept edge's chosen op)."""
        return [self.pre0, self.pre1] + [self.edges[edge_key(j, s)][op]
                                         for j, node in enumerate(self.nodes) for s, op in node]


def _supernet_keys(unit: nn.Module, supernet_unit: nn.Module) -> dict[str, str]:
    """Each of ``unit``'s state keys -> the key of the supernet unit of its layer that holds the same
    tensor: an edge's weights sit under the op ``unit``'s genotype chose there."""
    if not isinstance(unit, Cell) or unit.part != supernet_unit.part:
        raise ValueError("a supernet cell shares its weights with a cell of the same part only")
    ops = {edge_key(j, s): op for j, node in enumerate(unit.nodes) for s, op in node}
    keys = {}
    for key in unit.state_dict():
        if key.startswith("edges."):
            _, edge, rest = key.split(".", 2)
            keys[key] = f"edges.{edge}.{ops[edge]}.{rest}"
        else:
            keys[key] = key
    return keys


def inherit_weights(unit: nn.Module, source: nn.Module) -> None:
    """Copy a supernet unit's weights (and BatchNorm statistics) into ``unit`` of the same layer.

    For a :class:`Cell` each edge takes the weights of the op its genotype chose on that edge; a
    stem or the head is the same module in both and is copied whole.
    """
    if not isinstance(source, SuperCell):  # a stem or the head: the same module in both
        unit.load_state_dict(source.state_dict())
        return
    have = source.state_dict()
    unit.load_state_dict({key: have[there] for key, there in _supernet_keys(unit, source).items()})


def inherit_into_supernet(supernet_unit: nn.Module, unit: nn.Module) -> None:
    """Copy ``unit``'s weights (and BatchNorm statistics) into the supernet unit of its layer: the
    reverse of :func:`inherit_weights`. Each edge's op of ``unit``'s genotype takes that edge's weights;
    the other ops keep theirs. A stem or the head is the same module in both and is copied whole.
    """
    if not isinstance(supernet_unit, SuperCell):  # a stem or the head: the same module in both
        supernet_unit.load_state_dict(unit.state_dict())
        return
    mine = unit.state_dict()
    state = supernet_unit.state_dict()
    state.update({there: mine[key] for key, there in _supernet_keys(unit, supernet_unit).items()})
    supernet_unit.load_state_dict(state)


def inherit_shared(unit: nn.Module, source: nn.Module) -> list[str]:
    """Copy into ``unit`` every tensor that ``source`` (a unit of the same layer) has under the same
    name and shape; return their names.

    Between two cells of one part these are the input maps and the weights of each edge that holds
    a conv in both (edges are keyed by node and input, so a conv on another edge is not shared); a
    stem or the head is copied whole. The rest of ``unit`` keeps its weights.
    """
    have, mine = source.state_dict(), unit.state_dict()
    shared = [k for k, v in mine.items() if k in have and have[k].shape == v.shape]
    unit.load_state_dict({**mine, **{k: have[k] for k in shared}})
    return shared
