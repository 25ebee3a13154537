"""Age heads on standardized physics parameters: linear, small MLP, ordinal (cumulative logits), and the
class-conditional Gaussian of the population (:class:`~torchskin.training.population.PopulationHead`)."""
from __future__ import annotations

import torch
from torch import Tensor, nn

from ..errors import ConfigError
from .population import PopulationHead

HEADS = ("linear", "mlp", "ordinal", "population")


class OrdinalHead(nn.Module):
    """One score s = wᵀx and ordered thresholds b₁ < … < b_{K−1}: P(group > k) = σ(s − b_k).

    ``forward`` returns the K−1 cumulative logits; :func:`ordinal_to_log_probs` turns them
    into class log-probabilities.
    """

    def __init__(self, features: int, classes: int, dtype=None):
        super().__init__()
        self.score = nn.Linear(features, 1, dtype=dtype)
        self.first = nn.Parameter(torch.zeros(1, dtype=dtype))
        self.gaps = nn.Parameter(torch.zeros(classes - 2, dtype=dtype))

    def thresholds(self) -> Tensor:
        steps = nn.functional.softplus(self.gaps) + 1e-3
        return torch.cat([self.first, self.first + torch.cumsum(steps, 0)])

    def forward(self, x: Tensor) -> Tensor:
        return self.score(x) - self.thresholds()


def ordinal_to_log_probs(cumulative_logits: Tensor) -> Tensor:
    """``(N, K−1)`` logits of P(group > k) → ``(N, K)`` class log-probabilities."""
    above = torch.sigmoid(cumulative_logits)
    ones = torch.ones_like(above[:, :1])
    zeros = torch.zeros_like(above[:, :1])
    p = torch.cat([ones, above], 1) - torch.cat([above, zeros], 1)
    return torch.log(p.clamp_min(1e-12))


def build_head(kind: str, features: int, outputs: int, hidden: int = 16, dtype=None, per_curve: int = 1) -> nn.Module:
    """``linear``/``mlp`` give ``outputs`` logits (or 1 value for regression); ``ordinal`` cumulative logits;
    ``population`` the class log-likelihoods of ``features`` = curves × ``per_curve``."""
    if kind == "linear":
        return nn.Linear(features, outputs, dtype=dtype)
    if kind == "mlp":
        return nn.Sequential(nn.Linear(features, hidden, dtype=dtype), nn.Tanh(), nn.Linear(hidden, outputs, dtype=dtype))
    if kind == "ordinal":
        return OrdinalHead(features, outputs, dtype=dtype)
    if kind == "population":
        if features % per_curve:
            raise ConfigError(f"head 'population': {features} features are not whole curves of {per_curve}")
        return PopulationHead(features // per_curve, per_curve, outputs, dtype=dtype)
    raise ConfigError(f"head: expected one of {HEADS}, got {kind!r}")
