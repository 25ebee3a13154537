"""Fresnel transmission into a layer of index n ≥ 1 (there is no TIR from the outside), in the form
the layered and Jensen models evaluate per element (conventions: Fresnel and Snell)."""
from __future__ import annotations

import torch
from torch import Tensor


def refracted_cosine(sin: Tensor, inv_n2: Tensor, floor: float) -> Tensor:
    """cos θ' = √max(1 − sin²θ / n², ``floor``) of the refracted direction, ``inv_n2`` = 1/n².

    The floor keeps cos θ' (and what divides by it) finite where the refracted direction grazes
    (n = 1 at θ = π/2). Shapes broadcast; no input checks (hot path).

    Example:
        >>> round(float(refracted_cosine(torch.tensor(1.0), torch.tensor(1.0), 1e-12)), 6)
        1e-06
    """
    return torch.addcmul(torch.ones((), dtype=sin.dtype, device=sin.device), sin * sin, inv_n2,
                         value=-1.0).clamp_min(floor).sqrt_()


def transmission(cos: Tensor, cos_t: Tensor, n: Tensor) -> Tensor:
    """1 − ½(R_s + R_p) across the boundary, from cos θ, cos θ' (:func:`refracted_cosine`) and n.

    With r_s = (c − n c')/(c + n c') and r_p = (n c − c')/(n c + c'), 1 − r² = 4·(the product)/(the
    sum)², so T = 2ncc' [1/(c + nc')² + 1/(nc + c')²]: no cancellation at grazing incidence, and the
    same value in both directions (Fresnel reciprocity). Shapes broadcast; ``cos_t`` > 0 (no checks).

    Example:
        >>> n = torch.tensor(1.5)
        >>> round(float(transmission(torch.tensor(1.0), torch.tensor(1.0), n)), 6)   # 1 − 0.04
        0.96
    """
    g = n * cos_t
    return (g * (2.0 * cos)) * ((cos + g).pow(-2) + torch.addcmul(cos_t, n, cos).pow(-2))
