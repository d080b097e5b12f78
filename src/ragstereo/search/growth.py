"""Network-level growth (paper section 4.3.2, equations 5, 8 and 9).

Every layer holding a unit is a choice point whose candidates are the frozen units of earlier
scenes plus one new unit built from the new scene's genotype. Old units start with iteration
record ``c0`` and ``gamma`` times the new unit's probability; the new unit with record 0. Each
growth epoch samples a path and trains the new units on it; then paths are scored on the same
weights, each after its new units' BatchNorm statistics were rebuilt (the loop of
:mod:`ragstereo.search.loop`, shared with the cell search), with:

- ``error``  (eq. 5): 1 - sigma
- ``linear`` (eq. 8): mu sqrt(1 - sigma) + (1 - mu) log(phi_m / phi + 1)
- ``reuse``  (eq. 9, default): sqrt(1 - sigma) log(phi_m / phi + 1)

(``reuse_offset`` replaces the 1 inside the logarithm: 1.5 is the RAG reference's floor.)

with sigma the validation D1, phi_m the parameters of the sampled path that come from reused
(old) units, counted from the real units, and phi the target (``phi_ratio`` times the base
model's parameters: 1/2 supervised, 1 self-supervised). Finally the most probable unit of each
layer is kept and the new units that lost are deleted.

With ``new_head`` the head is not a choice: every scene gets a new one (the RAG reference gives each
task its own head outside the growth), and growth chooses among the other layers only. A detector's
``detection_head`` is always the scene's own (the paper's per-task box, class and disparity heads).

Growth of one part only (``parts``, the paper's ablation "Fea. Net grow" / "Mat. Net grow"): the
layers of the other part get no new candidate, so every scene reuses that part's units of the
first scene, frozen (the reading under which the paper's parameter counts of those rows, 0.17 M
and 0.38 M against 0.48 M for both, are possible).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import torch

from ragstereo.data.records import StereoRecord
from ragstereo.nn.genotype import Genotype
from ragstereo.nn.growing import GrowingNet
from ragstereo.nn.ops import PARTS
from ragstereo.core.seeds import derive_seed
from ragstereo.search.loop import MdenasConfig, run_mdenas
from ragstereo.train.trainer import JsonlLog, TrainConfig, Trainer, TrainTarget, batch_stream, recalibrate_batchnorm

SCORES = ("error", "linear", "reuse")
BUDGETS = ("literal", "relative")
TARGETS = ("open", "cap")
PAPER_UPDATES = 360  # updates of each layer's probabilities in the paper preset's growth: (100 - 10) epochs x 4


@dataclass(frozen=True)
class GrowthConfig(MdenasConfig):
    c0: float = 10.0
    gamma: float = 1.0              # old units' initial probability over the new unit's; 1, not the paper's 2:
                                    # under the additive update the prior holds for the whole growth, and at
                                    # the cpu budget gamma 2 reused 86 % (the paper: 40-57 %), gamma 1 44 % at
                                    # 0.085 px less error, seeds 0-2 (docs/results.md, "gamma 1 the default")
    score: str = "reuse"
    mu: float = 0.9
    phi_ratio: float = 0.5
    ranking: str = "dominance"  # MdeNAS's count-aware rule: the old units' record c0 keeps its meaning
    parts: tuple[str, ...] = PARTS  # the parts that grow; the others reuse the first scene's units, frozen
    new_head: bool = False          # every scene its own new head, outside the growth choice (as the RAG reference)
    budget: str = "literal"         # literal: c0 as given | relative: c0 as given at the paper's budget
                                    # (PAPER_UPDATES updates), scaled to this one (see at_budget)
    adapters: bool = False          # each growing layer also offers the previous scene's unit with BatchNorm of
                                    # the new scene's own (GrowingNet.add_adapter), beside reusing it frozen
    target: str = "open"            # open: log(phi_m / phi + 1) as equation 9 is written, more reuse always scores
                                    # more | cap: phi is a target, reuse beyond it earns nothing (min(phi_m, phi))
    reuse_offset: float = 1.0       # the reuse term is log(phi_m / phi + reuse_offset): 1 as equation 9 is
                                    # written (an all-new path scores 0 whatever its error); 1.5 as the RAG
                                    # reference's floor (never below log 1.5, so accuracy still ranks such paths)
    guard_steps: int = 0            # the reuse guard (search.guard, ours): > 0 trains the grown path (reused
                                    # units frozen) and a path of new units only this many steps each, and keeps
                                    # the new one where it validates better; 0: the grown path, as the paper

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "parts", tuple(self.parts))
        if not self.parts or any(p not in PARTS for p in self.parts) or len(set(self.parts)) != len(self.parts):
            raise ValueError(f"growth parts must be distinct names of {PARTS}, got {list(self.parts)}")
        if self.score not in SCORES:
            raise ValueError(f"growth score must be one of {SCORES}, got {self.score!r}")
        if self.budget not in BUDGETS:
            raise ValueError(f"growth budget must be one of {BUDGETS}, got {self.budget!r}")
        if self.target not in TARGETS:
            raise ValueError(f"growth target must be one of {TARGETS}, got {self.target!r}")
        for name in ("c0", "gamma", "mu", "phi_ratio", "reuse_offset"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"growth {name} must be a finite number, got {getattr(self, name)}")
        if self.gamma <= 0 or self.phi_ratio <= 0 or self.c0 < 0 or self.reuse_offset < 1:
            raise ValueError("growth needs gamma > 0, phi_ratio > 0, c0 >= 0 and reuse_offset >= 1")
        if self.guard_steps < 0:
            raise ValueError(f"growth guard_steps must be 0 or more, got {self.guard_steps}")

    @property
    def updates(self) -> int:
        """How often each layer's probabilities move: every scored sample of every epoch after the grace."""
        return max(self.epochs - self.grace_epochs, 0) * self.samples_per_epoch

    def at_budget(self) -> "GrowthConfig":
        """The settings growth runs with. ``literal``: these. ``relative``: c0 read as the paper's record
        at its budget of :data:`PAPER_UPDATES` updates and scaled to this one's (c0 times updates /
        PAPER_UPDATES), so the old units' record is the same share of the visits a growth makes. Under the
        dominance ranking a new unit can only gain while its record is below an old unit's, and only
        lose once above it; with c0 10 or 20 at the cpu preset's 28 updates no new unit's record ever
        reaches an old one's, so c0 10 and 20 give identical growth. Relative, c0 10 -> 0.78 and 20 ->
        1.56. alpha is not scaled: scaled as well (x 360 / 28) it outweighs the gamma prior and turns
        gamma's effect around (benchmarks/bench_growth_simulation.py)."""
        from dataclasses import replace

        if self.budget == "literal" or not self.updates:
            return self
        return replace(self, budget="literal", c0=self.c0 * self.updates / PAPER_UPDATES)


def validation_score(kind: str, sigma: float, phi_m: float, phi: float, mu: float = 0.9,
                     offset: float = 1.0, cap: bool = False) -> float:
    """The growth score of a sampled path with validation D1 ``sigma`` (a share in [0, 1]) whose reused
    units hold ``phi_m`` parameters, against the target ``phi``; ``offset`` inside the logarithm; with
    ``cap`` reuse beyond the target counts as the target."""
    accuracy = 1.0 - sigma
    if kind == "error":
        return accuracy
    reuse = math.log((min(phi_m, phi) if cap else phi_m) / phi + offset)
    if kind == "linear":
        return mu * math.sqrt(accuracy) + (1.0 - mu) * reuse
    if kind == "reuse":
        return math.sqrt(accuracy) * reuse
    raise ValueError(f"unknown growth score {kind!r}; known: {SCORES}")


def initial_state(num_old: Sequence[int], c0: float, gamma: float, grows: Sequence[bool] | None = None,
                  adapted: Sequence[bool] | None = None) -> tuple[list[list[float]], list[list[float]]]:
    """Per layer: probabilities (old units gamma times the new one, normalised) and records; a layer
    that does not grow (``grows`` False) has its old units only, equally likely. A layer with an adapter
    candidate (``adapted``, after the new unit) gives it the new unit's probability and record 0: it is
    trained on the scene like the new unit."""
    probs, counts = [], []
    for n, growing, adapter in zip(num_old, grows or [True] * len(num_old), adapted or [False] * len(num_old)):
        if not growing:
            probs.append([1.0 / n] * n)
            counts.append([c0] * n)
            continue
        fresh = 2 if adapter else 1
        new = 1.0 / (gamma * n + fresh)
        probs.append([gamma * new] * n + [new] * fresh)
        counts.append([c0] * n + [0.0] * fresh)
    return probs, counts


def layer_part(layer: str) -> str:
    """``feature_cell2`` -> ``feature``."""
    return layer.split("_", 1)[0]


def scene_owned(layer: str, config: GrowthConfig) -> bool:
    """Whether every scene gets a new unit of ``layer``, outside the growth choice: a detector's head, and
    the matching head with ``new_head``."""
    return layer == "detection_head" or (config.new_head and layer == "matching_head")


def _add_candidates(model: GrowingNet, genotype: Genotype, scene: int, config: GrowthConfig,
                    new_units: dict[str, torch.nn.Module] | None, device) -> tuple[list[int], list[bool], dict, list]:
    """Add the new units of the growing parts' layers (and, with ``config.adapters``, after each an adapter
    of the previous scene's unit); per layer the old units' count, whether it grows, the new units and
    whether it has an adapter."""
    num_old = [len(model.banks[name]) for name in model.layers]
    grows = [layer_part(name) in config.parts or scene_owned(name, config) for name in model.layers]
    new_units = {name: unit for name, unit in (new_units or model.new_units(genotype)).items()
                 if grows[model.layers.index(name)]}
    if len(model.scene_genotypes) != scene + 1:
        raise RuntimeError(f"begin_scene() for scene {scene} before its growth")
    for name, unit in new_units.items():
        model.add_new_unit(name, unit.to(device))
    adapted = [config.adapters and g and not scene_owned(name, config) for name, g in zip(model.layers, grows)]
    for k, (name, a) in enumerate(zip(model.layers, adapted)):
        if a:
            model.add_adapter(name, model.paths[-1][k])
    return num_old, grows, new_units, adapted


def grow(model: GrowingNet, genotype: Genotype, scene: int, train: Sequence[StereoRecord],
         val: Sequence[StereoRecord], train_config: TrainConfig, config: GrowthConfig, base_params: int,
         device: torch.device, seed: int, logger: JsonlLog | None = None, progress: bool = True,
         desc: str = "growth", new_units: dict[str, torch.nn.Module] | None = None) -> tuple[list[int], dict]:
    """Grow ``model`` for scene ``scene``; returns the scene's path and the growth log.

    Every unit already in ``model`` must be frozen. ``new_units`` (default: fresh units of
    ``genotype``) are the candidates added to every layer of the growing parts (``config.parts``;
    a layer of another part keeps to its old units). On return the chosen new units are in the
    banks (trained during growth) and the losing ones are gone.
    """
    if not val:
        raise ValueError("growth needs held-out validation pairs")
    given, config = config, config.at_budget()
    num_old, grows, new_units, adapted = _add_candidates(model, genotype, scene, config, new_units, device)
    # a fixed layer (a scene's own: scene_owned) has one candidate, its new unit: choice index 0 is bank index n
    fixed = {i: n for i, (name, n, g) in enumerate(zip(model.layers, num_old, grows)) if g and scene_owned(name, config)}
    probs, counts = initial_state(num_old, config.c0, config.gamma, grows, adapted)
    for i in fixed:
        probs[i], counts[i] = [1.0], [0.0]
    sampler = torch.Generator().manual_seed(derive_seed(seed, "sampler"))
    search = config.new_search([1 if i in fixed else n + g + a for i, (n, g, a) in
                                enumerate(zip(num_old, grows, adapted))], sampler, probs, counts)
    phi = config.phi_ratio * base_params
    state = {"path": [n if g else 0 for n, g in zip(num_old, grows)]}  # the sampled path the predictor runs

    def bank_path(choice):
        """A search sample -> the unit index of every layer."""
        return [fixed.get(i, k) for i, k in enumerate(choice)]

    def predict(left, right):
        return model.forward_path(state["path"], left, right)

    def on_path():
        return model.owned_units(state["path"], scene)

    params = [p for name, n, g, a in zip(model.layers, num_old, grows, adapted) if g
              for unit in model.banks[name][n:n + 1 + a] for p in unit.parameters() if p.requires_grad]
    phase = config.phase_training(train_config)
    target = TrainTarget(model, predict, params, lambda: model.train_only(on_path()))
    trainer = Trainer(target, train, phase, device=device, seed=seed, logger=logger,
                      total_steps=config.epochs * config.steps_per_epoch)
    calibration = batch_stream(train, phase, derive_seed(seed, "calibrate"), with_labels=False, shard=False)
    val_pairs = list(val)[: config.val_pairs]

    def apply(path):
        state["path"] = bank_path(path)

    def train_epoch(path, epoch):
        if on_path():  # an all-old path has nothing to train
            trainer.run(config.steps_per_epoch, f"{desc} {epoch + 1}/{config.epochs}", progress)

    def score(path):
        model.eval()
        recalibrate_batchnorm(on_path(), predict, calibration, config.recalibrate, device)  # new units only
        sigma = trainer.validate(val_pairs, desc)["d1"]
        _, phi_m = model.path_parameters(bank_path(path), scene)
        value = validation_score(config.score, sigma, phi_m, phi, config.mu, config.reuse_offset,
                                 config.target == "cap")
        return value, {"val_d1": sigma, "phi_m": phi_m}

    history = run_mdenas(search, config, apply, train_epoch, score)
    path = bank_path(search.best())
    for i, (name, n, growing, a) in enumerate(zip(model.layers, num_old, grows, adapted)):
        for index in (n + 1, n) if a else (n,):  # this scene's candidates of the layer that lost: deleted
            if growing and path[i] != index:
                model.remove_unit(name, index)
                path[i] -= path[i] > index
    return path, {"config": given.to_dict(), "run_with": {"c0": config.c0}, "phi": phi, "epochs": history,
                  "path": path, "layers": list(model.layers), "grows": grows, "adapted": adapted,
                  "reused_layers": [name for name, k in zip(model.layers, path) if model.reuses(name, k, scene)],
                  "adapters": [name for name, k in zip(model.layers, path) if model.adapts[name][k] >= 0]}
