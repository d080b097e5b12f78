"""Adaptation during inference: online over a stream (``stream --adapt``), after MADNet (Tonioni et
al., CVPR 2019), and per pair (``predict --refine``, :func:`refined`).

Each incoming frame runs the path chosen for it; the photometric + smoothness loss of that
prediction (no ground truth) is back-propagated and one Adam step (lr 1e-4 by default) moves:

- ``full``: every unit of the path;
- ``mad``: one block of the path, sampled per frame as MAD does: block probabilities are the
  softmax of a histogram of rewards; after each frame the loss expected by linear extrapolation
  of the two previous ones, ``2 l(t-1) - l(t-2)``, minus the frame's loss is the reward, the
  histogram decays by 0.99 and the blocks trained at the previous frame gain 0.01 x reward.

MADNet's blocks are its five pyramid levels, each with its own disparity output and loss. Our
network has one output, so the 18 layers are grouped into five blocks in forward order: the
Feature Net stems, the Feature Net cells, the Matching Net stems with the first half of its cells,
the second half of its cells, and the disparity head; every block is trained with the loss on the
final disparity (gradients pass through the later blocks without moving them). BatchNorm keeps its
running statistics (eval mode); its affine weights adapt with the rest of a block.

The model in memory changes; the saved one never does (``save_adapted`` writes a copy elsewhere).
Units shared by several scenes' paths (RAG's reused units) change for all of them: adaptation in
place forgets, which is what ``learn`` avoids.

Per pair, :func:`refined` takes a number of Adam steps on every weight with the same loss on the
one pair it answers, answers with the adapted weights and then restores the model's: each pair
starts from the model as saved, and nothing is learned across pairs. Where the answer is polished
(``predict``'s default), the loss is instead the network's distance from its own polished answer on the
pixels where SGBM agrees with it within :data:`AGREE_PX` (:func:`polished_target`): the photometric
loss raised the shipped base's error on the Motorcycle pair, the polished answer is a better teacher
than the views (docs/results.md, "--refine towards the polished answer").
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from ragstereo.core.checkpoint import load_checkpoint, save_checkpoint
from ragstereo.tasks.losses import self_supervised_loss
from ragstereo.core.seeds import derive_seed

MODES = ("none", "full", "mad")
AGREE_PX = 1.0  # a polished pixel teaches --refine where SGBM's accepted answer lies within this of it


def mad_blocks(layers: list[str]) -> list[list[str]]:
    """The network's layers in MAD's five blocks (see the module docstring)."""
    take = lambda prefix: [name for name in layers if name.startswith(prefix)]
    cells = take("matching_cell")
    half = (len(cells) + 1) // 2
    blocks = [take("feature_stem"), take("feature_cell"), take("matching_stem") + cells[:half], cells[half:],
              take("matching_head")]
    if sorted(sum(blocks, [])) != sorted(layers):
        raise ValueError(f"these layers do not form MAD's blocks: {layers}")
    return blocks


class OnlineAdapter:
    """Runs frames through a :class:`~ragstereo.inference.model.ContinualModel`, adapting it after each one."""

    def __init__(self, model, mode: str = "mad", lr: float = 1e-4, seed: int = 0, smooth_weight: float = 0.1):
        if mode not in ("full", "mad"):
            raise ValueError(f"adaptation mode must be full or mad, got {mode!r}")
        if not (lr > 0 and math.isfinite(lr)):
            raise ValueError(f"the adaptation learning rate must be positive, got {lr}")
        self.model, self.mode, self.smooth_weight = model, mode, smooth_weight
        self.optimizer = torch.optim.Adam([p for p in model.parameters()], lr=lr)
        self.rng = np.random.default_rng(derive_seed(seed, "mad"))
        self.histogram = np.zeros(5)
        self.previous: tuple[float, float] | None = None  # l(t-1), l(t-2)
        self.last_blocks: list[int] = []
        self.steps = 0

    def _sample(self) -> list[int]:
        if self.mode == "full":
            return list(range(5))
        p = np.exp(self.histogram - self.histogram.max())
        return [int(self.rng.choice(5, p=p / p.sum()))]

    def __call__(self, left: torch.Tensor, right: torch.Tensor, scene: int) -> tuple[torch.Tensor, dict]:
        """The disparity of the frame (from the weights before this frame's step) and what was adapted."""
        units = self.model.path_units(scene)
        blocks = mad_blocks(list(units))
        chosen = self._sample()
        trained = [p for b in chosen for name in blocks[b] for p in units[name].parameters()]
        for p in self.model.parameters():
            p.requires_grad_(False)
        for p in trained:
            p.requires_grad_(True)
        self.model.eval()
        with torch.enable_grad():
            disparity = self.model(left, right, scene)
            loss = self_supervised_loss(disparity, left, right, self.smooth_weight)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
        self.optimizer.step()
        self.optimizer.zero_grad(set_to_none=True)
        for p in trained:
            p.requires_grad_(False)
        value = float(loss.detach())
        self._reward(value)
        self.last_blocks, self.steps = chosen, self.steps + 1
        return disparity.detach(), {"adapt_loss": round(value, 5), "adapted": "+".join(map(str, chosen))}

    def _reward(self, loss: float) -> None:
        if self.mode != "mad":
            return
        l1, l2 = self.previous if self.previous is not None else (loss, loss)
        gain = (2 * l1 - l2) - loss
        self.histogram *= 0.99
        for b in self.last_blocks:
            self.histogram[b] += 0.01 * gain
        self.previous = (loss, l1)

    def summary(self) -> dict:
        p = np.exp(self.histogram - self.histogram.max())
        return {"mode": self.mode, "steps": self.steps, "block_probabilities": (p / p.sum()).round(4).tolist()}


def save_adapted(source: str | Path, model, out: str | Path, adaptation: dict) -> Path:
    """A copy of the checkpoint in ``source`` with the adapted network's weights, into ``out``."""
    manifest, tensors = load_checkpoint(source)
    state = model.net.state_dict()
    missing = [k for k in state if k not in tensors]
    if missing:
        raise ValueError(f"the adapted weights do not match the checkpoint's ({missing[0]} is not in it)")
    broken = [k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if broken:
        raise ValueError(f"the adapted weights are not finite ({broken[0]} and {len(broken) - 1} more hold NaN or "
                         "infinity; a learning rate too large?): the model is not saved")
    tensors = {**tensors, **{k: v.detach().cpu().contiguous() for k, v in state.items()}}
    return save_checkpoint(out, tensors, {**manifest, "adapted": {**adaptation, "from": str(Path(source).resolve())}})


def refined(predict, module: torch.nn.Module, steps: int, lr: float = 1e-3, smooth_weight: float = 0.1,
            progress: bool = False, target: tuple[torch.Tensor, torch.Tensor] | None = None):
    """A predictor that adapts ``module`` to each pair before answering it.

    ``predict(left, right)`` answers with ``module``'s weights; for every call, ``steps`` Adam steps
    (learning rate ``lr``) of the self-supervised loss of its answer on that pair (photometric +
    ``smooth_weight`` x edge-aware smoothness, no ground truth) move every weight of ``module``,
    the adapted network answers, and ``module``'s weights are restored. With ``target`` (a disparity
    and a mask of the answer's shape, :func:`polished_target`) the loss is the smooth L1 distance from that
    disparity on the mask's pixels instead. BatchNorm keeps its running statistics. A batch of pairs is
    adapted to jointly. ``steps`` 0 returns ``predict`` itself.
    """
    if steps < 0 or int(steps) != steps:
        raise ValueError(f"the refinement steps must be a whole number >= 0, got {steps}")
    if not (lr > 0 and math.isfinite(lr)):
        raise ValueError(f"the refinement learning rate must be positive, got {lr}")
    if steps == 0:
        return predict
    from tqdm import tqdm

    def run(left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        with torch.inference_mode(False):  # callers answer under inference mode; this needs gradients
            saved = {k: v.detach().clone() for k, v in module.state_dict().items()}
            params = list(module.parameters())
            flags = [p.requires_grad for p in params]
            was_training = module.training
            left, right = left.clone(), right.clone()  # inference tensors cannot be saved for backward
            goal = None if target is None else (target[0].clone(), target[1].clone())
            try:
                module.eval()
                for p in params:
                    p.requires_grad_(True)
                optimizer = torch.optim.Adam(params, lr=lr)
                with torch.enable_grad():
                    for _ in tqdm(range(steps), desc="refine on the pair", unit="step", leave=False,
                                  disable=not progress):
                        answer = predict(left, right).float()
                        loss = self_supervised_loss(answer, left, right, smooth_weight) if target is None else \
                            torch.nn.functional.smooth_l1_loss(answer[goal[1]], goal[0][goal[1]])
                        optimizer.zero_grad(set_to_none=True)
                        loss.backward()
                        optimizer.step()
                with torch.no_grad():
                    return predict(left, right).detach().clone()  # not a view of weights about to be restored
            finally:
                module.load_state_dict(saved)
                for p, flag in zip(params, flags):
                    p.requires_grad_(flag)
                module.train(was_training)

    return run


def polished_target(polished: np.ndarray, classical: np.ndarray, size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """What :func:`refined` adapts a network to: the (H, W) ``polished`` answer of a pair and the mask of its
    pixels where SGBM's accepted answer ``classical`` (0 where rejected) lies within :data:`AGREE_PX` of it,
    both resized to the network's input ``size`` (h, w): the disparity bilinearly and in the network's px,
    the mask kept where every pixel under it agreed. (1, h, w) float32 and bool tensors."""
    import torch.nn.functional as F

    agree = (classical > 0) & (np.abs(polished - classical) < AGREE_PX)
    disparity = torch.from_numpy(np.ascontiguousarray(polished, np.float32))[None, None]
    disparity = F.interpolate(disparity, size=size, mode="bilinear", align_corners=False)[0] * (size[1] / polished.shape[1])
    mask = F.interpolate(torch.from_numpy(agree.astype(np.float32))[None, None], size=size, mode="area")[0] > 0.99
    return disparity, mask
