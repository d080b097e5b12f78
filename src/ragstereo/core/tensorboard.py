"""A TensorBoard mirror of a run's logs (``--tensorboard``; the ``tensorboard`` extra).

Every record of ``metrics.jsonl`` becomes scalars: training steps (loss, gradient norm, learning
rate) and validations (EPE, D1) under their phase ("train cloudy", "search foggy", ...; the
search's epoch counter is dropped from the tag, the step keeps counting across epochs), and each
scene's row of the error matrix. After each scene the search and growth logs add, per epoch, the
conv probability of every cell edge, the new unit's probability of every layer and the mean
score of the epoch's samples. Open it with ``tensorboard --logdir RUN/tensorboard``.
"""

from __future__ import annotations

import re
from pathlib import Path

_EPOCH = re.compile(r"\s+\d+/\d+$")


def _phase(record: dict) -> str:
    return _EPOCH.sub("", str(record.get("phase", "run")))


class TensorBoardMirror:
    def __init__(self, logdir: str | Path):
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise RuntimeError("--tensorboard needs the tensorboard package: pip install 'ragstereo[tensorboard]'") \
                from None
        self.writer = SummaryWriter(str(logdir))

    def record(self, record: dict) -> None:
        """One record of ``metrics.jsonl``."""
        event, step = record.get("event"), int(record.get("step", 0))
        if event == "step":
            for key in ("loss", "grad_norm", "lr"):
                if key in record:
                    self.writer.add_scalar(f"{_phase(record)}/{key}", record[key], step)
        elif event == "val":
            for key in ("epe", "d1"):
                if key in record:
                    self.writer.add_scalar(f"{_phase(record)}/val_{key}", record[key], step)
        elif event == "scene":
            for j, (e, d) in enumerate(zip(record.get("epe", []), record.get("d1", []))):
                self.writer.add_scalar(f"matrix/epe_on_scene{j}", e, int(record.get("index", 0)))
                self.writer.add_scalar(f"matrix/d1_on_scene{j}", d, int(record.get("index", 0)))
        self.writer.flush()

    def scene_log(self, name: str, info: dict) -> None:
        """The search and growth logs of a learned scene (``scenes/<i>-<name>.json``)."""
        search, growth = info.get("search"), info.get("growth")
        if search:
            choices = search.get("choices", [])
            for entry in search.get("epochs", []):
                for (part, edge), p in zip(choices, entry["probs"]):
                    self.writer.add_scalar(f"search {name}/{part} edge {edge[0]}-{edge[1]} p(conv)", p[0],
                                           entry["epoch"])
                self._scores(f"search {name}", entry)
        if growth:
            layers = growth.get("layers") or [f"layer{k}" for k in range(len(growth.get("path", [])))]
            grows = growth.get("grows") or [True] * len(layers)
            for entry in growth.get("epochs", []):
                for layer, p, growing in zip(layers, entry["probs"], grows):
                    if growing:  # the new unit is the last candidate of a growing layer
                        self.writer.add_scalar(f"growth {name}/{layer} p(new unit)", p[-1], entry["epoch"])
                self._scores(f"growth {name}", entry)
        self.writer.flush()

    def _scores(self, tag: str, entry: dict) -> None:
        scores = [s["score"] for s in entry.get("samples", [])]
        if scores:
            self.writer.add_scalar(f"{tag}/mean sample score", sum(scores) / len(scores), entry["epoch"])

    def close(self) -> None:
        self.writer.close()
