"""A sparsely gated mixture of stereo experts (the MoE baseline).

Noisy top-k gating over image features: ``H = x W_g + N(0, 1) * softplus(x W_noise)`` (noise only
in training), ``G = softmax`` over the k largest entries of H (zero elsewhere), output
``sum_i G_i d_i`` where d_i is expert i's disparity; only the experts some frame selects run.
The gate reads the colour statistics of the left image (a fixed function, standardised with the
training images' statistics). W_g and W_noise start at zero. With k = 1 the gate would get no
gradient from the stereo loss, hence k = 2 by default. Balancing: the importance loss (squared
coefficient of variation of the summed gates over the batch) plus, as the load term, the same
of the mean full-softmax gate probability (a smooth stand-in for the paper's load estimator);
both weighted by ``balance`` and kept in :attr:`balance_loss` after a training forward.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from ragstereo.nn.experts import ExpertBank
from ragstereo.nn.network import NetConfig
from ragstereo.data.transforms import COLOUR_FEATURES, colour_statistics

GATE_FEATURES = COLOUR_FEATURES


def cv_squared(x: torch.Tensor) -> torch.Tensor:
    return x.var(unbiased=False) / (x.mean() ** 2 + 1e-10) if x.numel() > 1 else x.new_zeros(())


class MixtureOfExperts(nn.Module):
    def __init__(self, config: NetConfig, experts: int, k: int = 2, balance: float = 0.01):
        super().__init__()
        from ragstereo.nn.network import StereoNet

        self.config, self.k, self.balance = config, min(k, experts), balance
        self.bank = ExpertBank(config)
        for _ in range(experts):
            self.bank.add(StereoNet(config))
        self.w_gate = nn.Parameter(torch.zeros(GATE_FEATURES, experts))
        self.w_noise = nn.Parameter(torch.zeros(GATE_FEATURES, experts))
        self.register_buffer("feature_mean", torch.zeros(GATE_FEATURES))
        self.register_buffer("feature_std", torch.ones(GATE_FEATURES))
        self.balance_loss = torch.zeros(())

    def gate_features(self, left: torch.Tensor) -> torch.Tensor:
        return (colour_statistics(left) - self.feature_mean) / self.feature_std

    def gates(self, left: torch.Tensor) -> torch.Tensor:
        """(B, experts) gate values, k nonzero per row."""
        x = self.gate_features(left)
        clean = x @ self.w_gate
        logits = clean
        if self.training:
            logits = clean + torch.randn_like(clean) * F.softplus(x @ self.w_noise)
        top, idx = logits.topk(self.k, dim=1)
        gates = torch.zeros_like(logits).scatter(1, idx, F.softmax(top, dim=1))
        if self.training:
            self.balance_loss = self.balance * (cv_squared(gates.sum(0)) + cv_squared(F.softmax(clean, 1).mean(0)))
        return gates

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        gates = self.gates(left)
        out = None
        for e in range(gates.shape[1]):
            rows = (gates[:, e] > 0).nonzero()[:, 0]
            if len(rows) == 0:
                continue
            disp = self.bank.forward_scene(e, left[rows], right[rows]) * gates[rows, e, None, None]
            if out is None:
                out = disp.new_zeros((left.shape[0], *disp.shape[1:]))
            out = out.index_add(0, rows, disp)
        return out

    def structure(self) -> dict:
        return {"config": self.config.to_dict(), "experts": len(self.bank.experts), "k": self.k,
                "balance": self.balance}

    @classmethod
    def from_structure(cls, data: dict) -> "MixtureOfExperts":
        return cls(NetConfig.from_dict(data["config"]), data["experts"], data["k"], data["balance"])
