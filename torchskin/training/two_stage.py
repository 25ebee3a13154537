"""The two-stage head: the age head's optimum on fixed physics features, where joint training starts."""
from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor, nn


def solve_head(head: nn.Module, age_loss: Callable[[], Tensor], weight_decay: float, max_iter: int = 200,
               decayed: list[nn.Parameter] | None = None) -> float:
    """Set ``head``'s parameters (in place) to the minimum of ``age_loss() + weight_decay/2 · ‖θ‖²``
    (θ the ``decayed`` parameters, default every head parameter, as Adam's weight decay takes them), by
    L-BFGS with a strong-Wolfe line search; ``age_loss`` evaluates the head on fixed features. Returns
    the objective at the end.

    For the linear head with cross-entropy or squared error the objective is convex, so this is
    the two-stage classifier (an L2-penalised multinomial logistic regression, or ridge regression,
    on the standardized fitted parameters); the mlp and ordinal heads reach a local optimum from
    their initialization.
    """
    params = list(head.parameters())
    penalized = params if decayed is None else list(decayed)
    opt = torch.optim.LBFGS(params, lr=1.0, max_iter=max_iter, tolerance_grad=1e-9, tolerance_change=1e-12,
                            history_size=20, line_search_fn="strong_wolfe")

    def objective() -> Tensor:
        opt.zero_grad()
        loss = age_loss() + 0.5 * weight_decay * sum((p * p).sum() for p in penalized)
        loss.backward()
        return loss

    with torch.enable_grad():
        opt.step(objective)
        final = objective()
    opt.zero_grad()
    return float(final.detach())
