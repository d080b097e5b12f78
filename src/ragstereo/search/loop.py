"""The MdeNAS loop that cell search and network growth share: sample, train, score, update.

Each epoch samples one candidate per choice point, trains the model with that sample for
``steps_per_epoch`` iterations, then scores ``samples_per_epoch`` samples (the trained one and
fresh draws) on the same weights, forward passes only, and feeds each score to the multinomial
update. With several samples per epoch their scores are centred on the epoch's mean before the
update: every sample of an epoch sees the same weights, so the centring removes the supernet's
improvement between epochs, which would otherwise favour whatever is sampled late. The first
``grace_epochs`` sample uniformly and only train (the supernet warms up before it is judged, as
in single-path one-shot NAS).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable, Sequence

from ragstereo.search.mdenas import ESTIMATORS, RANKINGS, RULES, UPDATES, MultinomialSearch
from ragstereo.train.trainer import TrainConfig

SCHEDULES = ("constant", "inherit")


@dataclass(frozen=True)
class MdenasConfig:
    """What cell search and growth share: the budget, the update and how samples are scored."""

    epochs: int = 20
    steps_per_epoch: int = 20
    val_pairs: int = 8            # held-out pairs each sample is scored on
    alpha: float = 0.01
    update: str = "all"           # all (MdeNAS reference) | sampled (equation 7 as written)
    rule: str = "additive"        # additive (references) | softmax (equation 7 as written)
    estimator: str = "mean"       # mean | latest (reference)
    ranking: str = "mean"         # mean | dominance (MdeNAS's count-aware rule)
    samples_per_epoch: int = 1    # samples scored per epoch on the same weights (forward only)
    grace_epochs: int = 0         # epochs of uniform sampling and no update before the ranking starts
    recalibrate: int = 0          # training batches that rebuild a sample's BatchNorm statistics before scoring
    schedule: str = "constant"    # learning rate of the phase: constant after the warm-up | inherit (training's)

    def __post_init__(self):
        for name, known in (("update", UPDATES), ("rule", RULES), ("estimator", ESTIMATORS),
                            ("ranking", RANKINGS), ("schedule", SCHEDULES)):
            if getattr(self, name) not in known:
                raise ValueError(f"{name} must be one of {known}, got {getattr(self, name)!r}")
        for name in ("epochs", "steps_per_epoch", "grace_epochs", "recalibrate"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be 0 or more")
        if self.samples_per_epoch < 1 or self.val_pairs < 1:
            raise ValueError("samples_per_epoch and val_pairs must be at least 1")

    def to_dict(self) -> dict:
        return asdict(self)

    def new_search(self, num_candidates: Sequence[int], generator, probs=None, counts=None) -> MultinomialSearch:
        return MultinomialSearch(num_candidates, generator, self.alpha, probs, counts, update=self.update,
                                 rule=self.rule, estimator=self.estimator, ranking=self.ranking)

    def phase_training(self, train: TrainConfig) -> TrainConfig:
        """The training settings of the phase: the scene's, with this phase's schedule."""
        from dataclasses import replace

        return train if self.schedule == "inherit" else replace(train, schedule="constant")


Sample = list[int]


def run_mdenas(search: MultinomialSearch, config: MdenasConfig, apply: Callable[[Sample], None],
               train: Callable[[Sample, int], None], score: Callable[[Sample], tuple[float, dict]],
               active: Callable[[Sample], list[bool]] | None = None) -> list[dict]:
    """Run ``config.epochs`` epochs of the loop; returns one log entry per epoch.

    ``apply(sample)`` makes the model run ``sample``; ``train(sample, epoch)`` trains it (after
    ``apply``); ``score(sample)`` validates it (after ``apply``) and returns the score (higher is
    better) and what to log beside it. ``active(sample)`` names the choice points the sample ran
    (default: all); only those record its score.
    """
    history = []
    for epoch in range(config.epochs):
        warm = epoch < config.grace_epochs
        trained = search.sample(uniform=warm)
        apply(trained)
        train(trained, epoch)
        if warm:
            history.append({"epoch": epoch, "grace": True, "trained": trained,
                            "probs": [p.tolist() for p in search.probs]})
            continue
        samples = [trained] + [search.sample() for _ in range(config.samples_per_epoch - 1)]
        scored = []
        for sample in samples:
            apply(sample)
            scored.append(score(sample))
        values = [value for value, _ in scored]
        centre = sum(values) / len(values) if len(values) > 1 else 0.0
        for sample, value in zip(samples, values):
            search.update(sample, value - centre, None if active is None else active(sample))
        history.append({"epoch": epoch, "trained": trained,
                        "samples": [{"sample": s, "score": v, **info} for s, (v, info) in zip(samples, scored)],
                        "probs": [p.tolist() for p in search.probs]})
    return history
