"""The Scene Router: one autoencoder per scene; a frame goes to the scene that reconstructs it best.

Inputs are standardised with the first scene's feature statistics (fixed from then on, so every
autoencoder sees one input space) and squashed with a sigmoid, as in Expert Gate. A new scene's
autoencoder trains on its scene's training features; the earlier ones are frozen. Each scene's
reconstruction error is calibrated on its held-out features: ``z = (e - mean) / std`` of the
errors there. A frame whose best z exceeds ``unknown_z`` is unlike every known scene; it
is still answered by the closest path, and flagged.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import torch

from ragstereo.core import distributed
from ragstereo.router.autoencoder import Autoencoder, mse_per_sample, scene_contrastive_loss


@dataclass(frozen=True)
class RouterConfig:
    code: int = 16             # hidden units of each autoencoder
    steps: int = 400           # full-batch Adam steps per scene
    lr: float = 1e-2
    weight_decay: float = 1e-4
    tau: float = 2.0           # temperature of the scene contrastive loss
    lam: float = 0.1           # its weight; 0 is the plain Expert-Gate autoencoder
    scale: float = 0.5         # image scale the features are computed at
    unknown_z: float = 4.0     # calibrated error above which a frame is flagged unknown
    window: int = 1            # majority window over the last decisions in a stream (1: off)
    similarity: str = "inverse"  # of the contrastive term: inverse MSE (the paper) | log: -log MSE (does not saturate)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Route:
    """Per frame of a batch: the chosen scene, raw and calibrated errors, the unknown flag."""

    scene: torch.Tensor        # (B,) long
    errors: torch.Tensor       # (B, S) reconstruction MSE per scene's autoencoder
    z: torch.Tensor            # (B, S) calibrated errors
    unknown: torch.Tensor      # (B,) bool


class SceneRouter(torch.nn.Module):
    def __init__(self, dim: int, config: RouterConfig = RouterConfig()):
        super().__init__()
        self.dim, self.config = dim, config
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        self.autoencoders = torch.nn.ModuleList()
        self.calibration: list[tuple[float, float]] = []  # (mean, std) of errors on held-out features

    def __len__(self) -> int:
        return len(self.autoencoders)

    def prepare(self, features: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid((features - self.mean) / self.std)

    def add_scene(self, train: torch.Tensor, held_out: torch.Tensor, seed: int = 0) -> dict:
        """Train the next scene's autoencoder on ``train`` features (N, dim); old ones stay frozen."""
        if train.ndim != 2 or train.shape[1] != self.dim or len(train) < 2:
            raise ValueError(f"router training features must be (N >= 2, {self.dim}), got {tuple(train.shape)}")
        start = time.perf_counter()
        if not self.autoencoders:  # the input space, fixed by the first scene
            self.mean.copy_(train.mean(0))
            self.std.copy_(train.std(0).clamp_min(1e-6))
        for p in self.parameters():
            p.requires_grad_(False)
        x = self.prepare(train)
        with torch.no_grad():
            old = [ae(x) for ae in self.autoencoders]
        generator = torch.Generator().manual_seed(seed)
        with torch.random.fork_rng(devices=[]):  # leave the global stream to the stereo training
            ae = Autoencoder(self.dim, self.config.code)
        with torch.no_grad():
            for p in ae.parameters():
                p.copy_(torch.empty_like(p).uniform_(-1, 1, generator=generator) / math.sqrt(p.shape[-1]))
        ae.to(train.device)
        opt = torch.optim.Adam(ae.parameters(), lr=self.config.lr, weight_decay=self.config.weight_decay)
        for _ in range(self.config.steps):
            recon = ae(x)
            mse = mse_per_sample(recon, x).mean()
            con = scene_contrastive_loss(x, recon, old, self.config.tau, self.config.similarity)
            loss = mse + self.config.lam * con
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        ae.requires_grad_(False)
        ae.eval()
        self.autoencoders.append(ae)
        distributed.broadcast_state(self)  # every rank routes with rank 0's autoencoders
        calib = held_out if len(held_out) >= 2 else train
        err = self.errors(calib)[:, -1]
        self.calibration.append((float(err.mean()), float(err.std().clamp_min(1e-3 * float(err.mean()) + 1e-12))))
        return {"mse": float(mse.detach()), "contrastive": float(con.detach()),
                "calibration": list(self.calibration[-1]), "frames": len(train),
                "seconds": round(time.perf_counter() - start, 2)}

    @torch.no_grad()
    def errors(self, features: torch.Tensor) -> torch.Tensor:
        """(B, dim) -> (B, S) reconstruction error of every scene's autoencoder."""
        x = self.prepare(features)
        return torch.stack([mse_per_sample(ae(x), x) for ae in self.autoencoders], 1)

    @torch.no_grad()
    def route(self, features: torch.Tensor) -> Route:
        if not self.autoencoders:
            raise RuntimeError("the router has no scene yet")
        errors = self.errors(features)
        mean = errors.new_tensor([m for m, _ in self.calibration])
        std = errors.new_tensor([s for _, s in self.calibration])
        z = (errors - mean) / std
        scene = errors.argmin(1)
        best_z = z.gather(1, scene[:, None])[:, 0]
        return Route(scene, errors, z, best_z > self.config.unknown_z)

    # -- checkpoint ---------------------------------------------------------------------------------

    def description(self) -> dict:
        return {"dim": self.dim, "config": self.config.to_dict(), "scenes": len(self),
                "calibration": [list(c) for c in self.calibration]}

    @classmethod
    def from_description(cls, data: dict) -> "SceneRouter":
        router = cls(data["dim"], RouterConfig(**data["config"]))
        for _ in range(data["scenes"]):
            router.autoencoders.append(Autoencoder(router.dim, router.config.code).requires_grad_(False))
        router.calibration = [tuple(c) for c in data["calibration"]]
        return router.eval()


def majority(decisions: list[int], window: int) -> int:
    """The most frequent of the last ``window`` decisions; ties go to the most recent of them."""
    recent = decisions[-window:]
    counts = {d: recent.count(d) for d in recent}
    best = max(counts.values())
    return next(d for d in reversed(recent) if counts[d] == best)
