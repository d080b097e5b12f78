"""One-layer autoencoders over image features and the scene contrastive loss (paper, Scene Router).

The autoencoder follows Expert Gate: the (standardised, then sigmoid-squashed) feature vector
goes through one hidden ReLU layer and a sigmoid output. The similarity of two vectors is the
inverse of their mean squared error. For a new scene the loss is

    L_auto = MSE(x_hat_n, x_n) + lambda * L_con,
    L_con  = -log( exp(s_nn / tau) / (exp(s_nn / tau) + sum_i exp(s_no_i / tau)) ),

with s_nn = sim(x_hat_n, x_n) and s_no_i = sim(x_hat_n, x_hat_o^i), x_hat_o^i the reconstruction
of x_n by the frozen autoencoder of earlier scene i. ``lambda = 0`` is the plain Expert-Gate
autoencoder.
"""

from __future__ import annotations

import torch
import torch.nn as nn

EPS = 1e-8  # keeps the inverse MSE finite for an exact reconstruction


class Autoencoder(nn.Module):
    def __init__(self, dim: int, code: int):
        super().__init__()
        self.encode = nn.Linear(dim, code)
        self.decode = nn.Linear(code, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.decode(torch.relu(self.encode(x))))


def mse_per_sample(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(B, D), (B, D) -> (B,) mean squared error over the feature dimension."""
    return (a - b).pow(2).mean(1)


SIMILARITIES = ("inverse", "log")


def similarity(a: torch.Tensor, b: torch.Tensor, kind: str = "inverse") -> torch.Tensor:
    """Per sample: the inverse mean squared error (the paper's), or ``log``: minus its logarithm.

    Once an autoencoder fits its scene, 1 / MSE reaches the hundreds, so exp(s / tau) of the new
    scene dwarfs the old ones' and the contrastive term and its gradient vanish; -log MSE keeps
    the same order of the candidates on a scale where their softmax does not saturate.
    """
    mse = mse_per_sample(a, b) + EPS
    if kind == "inverse":
        return 1.0 / mse
    if kind == "log":
        return -torch.log(mse)
    raise ValueError(f"similarity must be one of {SIMILARITIES}, got {kind!r}")


def scene_contrastive_loss(x: torch.Tensor, recon_new: torch.Tensor, recon_old: list[torch.Tensor],
                           tau: float = 2.0, kind: str = "inverse") -> torch.Tensor:
    """L_con averaged over the batch; zero when there is no earlier scene."""
    if not recon_old:
        return x.new_zeros(())
    logits = torch.stack([similarity(recon_new, x, kind)] + [similarity(recon_new, r, kind) for r in recon_old],
                         1) / tau
    return (torch.logsumexp(logits, 1) - logits[:, 0]).mean()
