"""Cell-level search for a new scene (paper section 4.3.1).

The supernet holds every candidate op on every edge of the Feature Net and Matching Net cells
(cells of one part share one genotype, so the choice points are those of the two cell types:
an op per edge, and an input pair per node). Each search epoch samples a genotype (each node's
two inputs, an op on each) and trains the supernet's path of it for
``steps_per_epoch`` iterations; then samples are scored on held-out training pairs (never test
pairs, never augmented crops) with 1 - D1, after their BatchNorm statistics were rebuilt for the
sample (:mod:`ragstereo.search.loop`); only the choice points the sample ran are updated. The
derived genotype keeps, per node, the most probable input pair and the most probable op on each
of its edges, optionally with at most ``max_skip`` skip edges per cell.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Sequence

import torch

from ragstereo.data.records import StereoRecord
from ragstereo.nn.genotype import STEPS, Genotype, all_edges, edges_of_node
from ragstereo.nn.network import NetConfig, StereoNet, load_from
from ragstereo.nn.ops import PARTS, op_names
from ragstereo.core.seeds import derive_seed
from ragstereo.search.loop import MdenasConfig, run_mdenas
from ragstereo.search.mdenas import MultinomialSearch
from ragstereo.train.trainer import (JsonlLog, TrainConfig, Trainer, TrainTarget, batch_stream, eval_batches,
                                    recalibrate_batchnorm)

EDGE_RANKINGS = ("non-skip", "max")
SEARCH_METHODS = ("mdenas", "forward")
SCORINGS = ("d1", "epe")
RELATED_UNITS = ("shared", "whole")


@dataclass(frozen=True)
class SearchConfig(MdenasConfig):
    edge_ranking: str = "non-skip"  # rank a node's edges by their non-skip op (references) | by their best op
    max_skip: int | None = 2        # at most this many skip edges per cell (P-DARTS, DARTS+: 2); None: no cap
    inherit: bool = True            # the scene's new units start from the supernet's weights of their ops
    inherit_base: bool = True       # with a pretrained start, a scene that keeps the base genotype takes the base
    inherit_related: bool = False   # from the second scene on, what the most related earlier scene's units share
                                    # with them comes from those (Expert Gate's warm start)
    related_units: str = "shared"   # with inherit_related: shared (every tensor of the same name and shape, so a
                                    # cell of another genotype mixes two weight sets) | whole (a unit is copied whole
                                    # where its cell is the related unit's, stems and head always; else it keeps its
                                    # own start: one source per unit)
    guard_steps: int = 0            # > 0: a derived genotype replaces the base one only if it validates better
                                    # after this many training steps, both from their inherited weights (search.guard)
    method: str = "mdenas"          # mdenas (the paper's multinomial search) | forward (search.forward: the pool
                                    # fine-tuned on the scene, then candidates scored by forward passes only)
    candidates: int = 24            # forward: genotypes scored, the base genotype among them
    rescore: int = 3                # forward: the best this many are scored again on the second half of the val pairs
    calibration_pairs: int = 4      # forward, and mdenas with scoring "epe": full-size training pairs that rebuild
                                    # each scored path's BatchNorm (the same pairs for every path)
    scoring: str = "d1"             # mdenas: d1 (1 - D1 on val_pairs held-out pairs after recalibrate augmented
                                    # training batches, as measured so far) | epe (-EPE on every held-out pair after
                                    # the shared full-size calibration, as the forward search scores)

    def __post_init__(self):
        super().__post_init__()
        if self.edge_ranking not in EDGE_RANKINGS:
            raise ValueError(f"edge_ranking must be one of {EDGE_RANKINGS}, got {self.edge_ranking!r}")
        if self.max_skip is not None and self.max_skip < 0:
            raise ValueError("max_skip must be 0 or more")
        if self.guard_steps < 0:
            raise ValueError("guard_steps must be 0 or more")
        if self.method not in SEARCH_METHODS:
            raise ValueError(f"search method must be one of {SEARCH_METHODS}, got {self.method!r}")
        if self.related_units not in RELATED_UNITS:
            raise ValueError(f"related_units must be one of {RELATED_UNITS}, got {self.related_units!r}")
        if self.scoring not in SCORINGS:
            raise ValueError(f"search scoring must be one of {SCORINGS}, got {self.scoring!r}")
        if self.candidates < 1 or self.rescore < 1 or self.calibration_pairs < 1:
            raise ValueError("candidates, rescore and calibration_pairs must be at least 1")


CHOICES = [(part, edge) for part in PARTS for edge in all_edges()]
"""The op choice points, one per edge of each part's cell DAG (candidates: the part's ops)."""
INPUTS = [(part, j) for part in PARTS for j in range(STEPS)]
"""The input choice points, one per node of each part (candidates: :func:`input_pairs`)."""


def input_pairs(node: int) -> list[tuple[int, int]]:
    """The pairs of distinct states node ``node`` may sum, in a fixed order."""
    return list(itertools.combinations(edges_of_node(node), 2))


def num_candidates() -> list[int]:
    """Candidates per choice point: the ops of every edge (:data:`CHOICES`), then the input pairs of
    every node (:data:`INPUTS`)."""
    return [len(op_names(part)) for part, _ in CHOICES] + [len(input_pairs(j)) for _, j in INPUTS]


def sample_genotype(sampled: Sequence[int]) -> Genotype:
    """Candidate indices (one per choice point of :func:`num_candidates`) -> the genotype they name:
    each node's input pair, and on each of its two edges that edge's op."""
    ops = {choice: op_names(choice[0])[k] for choice, k in zip(CHOICES, sampled)}
    pairs = {choice: input_pairs(choice[1])[k] for choice, k in zip(INPUTS, sampled[len(CHOICES):])}
    return Genotype(**{part: tuple(tuple((i, ops[(part, (j, i))]) for i in pairs[(part, j)]) for j in range(STEPS))
                       for part in PARTS})


def active_choices(sampled: Sequence[int]) -> list[bool]:
    """Which choice points ran in the sample: every input point, and the op points of the kept edges."""
    genotype = sample_genotype(sampled)
    kept = {(part, (j, i)) for part in PARTS for j, node in enumerate(genotype.part(part)) for i, _ in node}
    return [choice in kept for choice in CHOICES] + [True] * len(INPUTS)


def derive_genotype(search: MultinomialSearch, edge_ranking: str = "non-skip",
                    max_skip: int | None = None) -> Genotype:
    """The genotype of the most probable choices: per node the most probable input pair, on each of its
    edges the most probable op, with at most ``max_skip`` skip edges per cell (the least confident skips
    become their best other op). A search state without input choice points (logs written before the
    supernet ran genotypes) ranks a node's edges instead, by their non-skip op (``edge_ranking``
    "non-skip", as the LEAStereo and RAG reference decoders) or their best op ("max")."""
    probs = {choice: p for choice, p in zip(CHOICES, search.probs)}
    pair_probs = dict(zip(INPUTS, search.probs[len(CHOICES):]))
    parts = {}
    for part in PARTS:
        names = op_names(part)
        ops = [k for k, name in enumerate(names) if name != "skip"]

        def strength(edge):
            p = probs[(part, edge)]
            return float(p[ops].max() if edge_ranking == "non-skip" and ops else p.max())

        chosen = {}
        for j in range(STEPS):
            if (part, j) in pair_probs:
                inputs = input_pairs(j)[int(torch.argmax(pair_probs[(part, j)]))]
            else:
                inputs = sorted(edges_of_node(j), key=lambda i: (-strength((j, i)), i))[:2]
            for i in inputs:
                chosen[(j, i)] = names[int(torch.argmax(probs[(part, (j, i))]))]
        skips = sorted((e for e, op in chosen.items() if op == "skip"), key=lambda e: float(probs[(part, e)][
            names.index("skip")]))
        while max_skip is not None and len(skips) > max_skip and ops:
            edge = skips.pop(0)  # the least confident skip becomes its best other op
            chosen[edge] = names[max(ops, key=lambda k: float(probs[(part, edge)][k]))]
        parts[part] = tuple(tuple((i, chosen[(j, i)]) for i in sorted(i for (jj, i) in chosen if jj == j))
                            for j in range(STEPS))
    return Genotype(**parts)


def search_cells(train: Sequence[StereoRecord], val: Sequence[StereoRecord], net_config: NetConfig,
                 train_config: TrainConfig, config: SearchConfig, device: torch.device, seed: int,
                 logger: JsonlLog | None = None, progress: bool = True,
                 desc: str = "search", start: StereoNet | None = None) -> tuple[Genotype, dict, StereoNet]:
    """Search the cells for one scene; returns the genotype, the search log and the trained supernet
    (which starts from ``start``'s weights, a pretrained supernet, when given). ``config.method``
    "forward" is :func:`ragstereo.search.forward.search_forward`; the rest of this function is MdeNAS."""
    if config.method == "forward":
        from ragstereo.search.forward import search_forward

        return search_forward(train, val, net_config, train_config, config, device, seed, logger, progress, desc, start)
    if not val:
        raise ValueError("cell search needs held-out validation pairs")
    sampler = torch.Generator().manual_seed(derive_seed(seed, "sampler"))
    search = config.new_search(num_candidates(), sampler)
    supernet = StereoNet(net_config, supernet=True)
    if start is not None:
        load_from(supernet, start)
    supernet = supernet.to(device)
    phase = config.phase_training(train_config)
    trainer = Trainer(TrainTarget(supernet), train, phase, device=device, seed=seed, logger=logger,
                      total_steps=config.epochs * config.steps_per_epoch)
    calibration = batch_stream(train, phase, derive_seed(seed, "calibrate"), with_labels=False, shard=False)
    val_pairs = list(val)[: config.val_pairs]

    def train_epoch(sample, epoch):
        trainer.run(config.steps_per_epoch, f"{desc} {epoch + 1}/{config.epochs}", progress)

    if config.scoring == "epe":  # every path judged alike: the same full-size calibration, every held-out pair
        from ragstereo.search.forward import score_path

        shared = list(eval_batches(list(train)[: config.calibration_pairs], train_config.eval_batch))

        def score(sample):
            result = score_path(supernet, sample_genotype(sample), shared, list(val), device, train_config.eval_batch)
            return -result["epe"], {"val_epe": result["epe"], "val_d1": result["d1"]}
    else:
        def score(sample):
            supernet.eval()
            recalibrate_batchnorm(supernet.active_modules(), supernet, calibration, config.recalibrate, device)
            d1 = trainer.validate(val_pairs, desc)["d1"]
            return 1.0 - d1, {"val_d1": d1}

    history = run_mdenas(search, config, lambda s: supernet.sample(sample_genotype(s)), train_epoch, score,
                         active_choices)
    genotype = derive_genotype(search, config.edge_ranking, config.max_skip)
    supernet.eval()
    return genotype, {"config": config.to_dict(), "choices": [[p, list(e)] for p, e in CHOICES],
            "inputs": [[p, j] for p, j in INPUTS], "epochs": history,
                      "genotype": genotype.to_dict(), "state": search.state_dict()}, supernet
