"""Cell-level search for a new scene (paper section 4.3.1).

The supernet holds every candidate op on every edge of the Feature Net and Matching Net cells
(cells of one part share one genotype, so the choice points are the edges of the two cell
types). Each search epoch samples one op per edge, trains the supernet with it for
``steps_per_epoch`` iterations, validates on held-out training pairs (never test pairs, never
augmented crops), and feeds 1 - D1 to the multinomial update. The derived genotype keeps, per
node, the two incoming edges whose most probable op is most probable (over all ops, skip
included) and the most probable op on each.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Sequence

import torch

from ragstereo.data.records import StereoRecord
from ragstereo.nn.genotype import STEPS, Genotype, all_edges, edges_of_node
from ragstereo.nn.network import NetConfig, StereoNet
from ragstereo.nn.ops import PARTS, op_names
from ragstereo.search.mdenas import MultinomialSearch
from ragstereo.training import JsonlLog, TrainConfig, Trainer


@dataclass(frozen=True)
class SearchConfig:
    epochs: int = 20
    steps_per_epoch: int = 20
    val_pairs: int = 8
    alpha: float = 0.01
    update: str = "sampled"

    def to_dict(self) -> dict:
        return asdict(self)


CHOICES = [(part, edge) for part in PARTS for edge in all_edges()]


def choice_dict(sampled: Sequence[int]) -> dict[str, dict[tuple[int, int], str]]:
    """Candidate indices (one per edge of :data:`CHOICES`) -> ``{part: {edge: op}}``."""
    out: dict[str, dict] = {part: {} for part in PARTS}
    for (part, edge), k in zip(CHOICES, sampled):
        out[part][edge] = op_names(part)[k]
    return out


def derive_genotype(search: MultinomialSearch) -> Genotype:
    probs = {choice: p for choice, p in zip(CHOICES, search.probs)}
    parts = {}
    for part in PARTS:
        nodes = []
        for j in range(STEPS):
            ranked = sorted(edges_of_node(j), key=lambda i: (-float(probs[(part, (j, i))].max()), i))
            nodes.append(tuple((i, op_names(part)[int(torch.argmax(probs[(part, (j, i))]))])
                               for i in sorted(ranked[:2])))
        parts[part] = tuple(nodes)
    return Genotype(**parts)


def search_cells(train: Sequence[StereoRecord], val: Sequence[StereoRecord], net_config: NetConfig,
                 train_config: TrainConfig, config: SearchConfig, device: torch.device, seed: int,
                 logger: JsonlLog | None = None, progress: bool = True, desc: str = "search") -> tuple[Genotype, dict]:
    """Search the cells for one scene; returns the genotype and the search log."""
    if not val:
        raise ValueError("cell search needs held-out validation pairs")
    generator = torch.Generator().manual_seed(seed)
    search = MultinomialSearch([len(op_names(part)) for part, _ in CHOICES], generator, config.alpha,
                               update=config.update)
    supernet = StereoNet(net_config, supernet=True).to(device)
    trainer = Trainer(supernet, supernet, supernet.parameters(), train, train_config, net_config.maxdisp, device,
                      seed, logger, total_steps=config.epochs * config.steps_per_epoch)
    history = []
    for epoch in range(config.epochs):
        sampled = search.sample()
        supernet.sample(choice_dict(sampled))
        trainer.run(config.steps_per_epoch, f"{desc} {epoch + 1}/{config.epochs}", progress)
        d1 = trainer.validate(list(val)[: config.val_pairs], desc)["d1"]
        search.update(sampled, 1.0 - d1)
        history.append({"epoch": epoch, "sampled": sampled, "val_d1": d1, "probs": [p.tolist() for p in search.probs]})
    genotype = derive_genotype(search)
    return genotype, {"config": config.to_dict(), "choices": [[p, list(e)] for p, e in CHOICES], "epochs": history,
                      "genotype": genotype.to_dict(), "state": search.state_dict()}
