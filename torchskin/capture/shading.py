"""A scattering model's shading of the masked pixels of a capture under a set of lights (conventions: Spherical gradient illumination):
per-pixel parameters through the model's indexed evaluation, and the radiance per pixel and light,
evaluated in bounded chunks."""
from __future__ import annotations

import math

import torch
from torch import Tensor
from torch.utils.checkpoint import checkpoint

from ..geometry import beckmann_angles
from ..models.base import ScatteringModel
from ..models.directions import Directions


def pixel_parameters(model: ScatteringModel, regions: Tensor | None, mask: Tensor) -> dict[str, Tensor]:
    """Physical parameters per masked pixel ``(P,)`` through the model's indexed evaluation
    (:meth:`~torchskin.models.base.ScatteringModel.physical` with ``index``), so the autograd
    graph to the model's raw parameters is kept and only the pixels' elements are mapped:
    batch shape ``()`` is expanded, ``(R,)`` is indexed by the region labels ``(B, H, W)`` present
    and gathered to their pixels, and ``(B, H, W)`` by the mask ``(B, 1, H, W)``.

    Example:
        >>> from torchskin.models import Lambertian
        >>> mask = torch.ones(1, 1, 2, 2, dtype=torch.bool)
        >>> pixel_parameters(Lambertian(albedo=0.5), None, mask)["albedo"].tolist()
        [0.5, 0.5, 0.5, 0.5]
    """
    bs = tuple(model.batch_shape)
    on = mask[:, 0]
    if bs == ():
        count = int(on.sum())
        return {k: v.expand(count) for k, v in model.physical().items()}
    if regions is not None:
        if len(bs) != 1:
            raise ValueError(f"model: with a region map, batch_shape must be (regions,), got {bs}")
        if tuple(regions.shape) != tuple(on.shape) or regions.dtype.is_floating_point or regions.dtype == torch.bool:
            raise ValueError(f"regions: expected integer labels of shape {tuple(on.shape)} (B, H, W), "
                             f"got {regions.dtype} {tuple(regions.shape)}")
        if int(regions.max()) >= bs[0] or int(regions.min()) < 0:
            raise ValueError(f"regions: labels must lie in [0, {bs[0]}) for the model's batch_shape")
        # map each region present once (not once per pixel), then gather it to its pixels
        used, which = torch.unique(regions[on].long(), return_inverse=True)
        return {k: v[which] for k, v in model.physical(index=used).items()}
    if bs == tuple(on.shape):
        return model.physical(index=on)
    raise ValueError(f"model: batch_shape {bs} is neither (), (regions,) with a region map, nor (B, H, W)")


def channel_parameters(models, regions: Tensor | None, mask: Tensor) -> dict[str, Tensor]:
    """:func:`pixel_parameters` of one model per color channel, stacked: ``(P, channels)`` each. The
    models must be of one kind (one registry name), so that one model's ``evaluate`` shades every channel."""
    kinds = {getattr(m, "registry_name", type(m).__name__) for m in models}
    if len(kinds) != 1:
        raise ValueError(f"model: one model per channel must be of one kind, got {sorted(kinds)}")
    per = [pixel_parameters(m, regions, mask) for m in models]
    return {k: torch.stack([p[k] for p in per], -1) for k in per[0]}


def pixel_shading(model, params: dict[str, Tensor], normals: Tensor, lights: Tensor, view: Tensor,
                  item: Tensor | None = None, chunk: int = 1 << 22) -> Tensor:
    """Model radiance ``(P, N)`` for per-pixel normals ``(P, 3)`` and light directions ``(N, 3)``,
    or per batch item ``(B, N, 3)`` with ``item (P,)`` the batch item of each pixel. With parameters
    ``(P, C)`` per pixel and channel (:func:`channel_parameters`) the radiance is ``(P, N, C)``: the
    channels share the angles, computed once.

    Evaluated in chunks of about ``chunk`` pixel-light pairs. When a graph is being built (a
    parameter or the normals require a gradient) each chunk is checkpointed
    (:func:`torch.utils.checkpoint.checkpoint`): only its inputs and its ``(p, N)`` output are
    kept, and backward recomputes it, so memory stays bounded by the chunk, not by ``P · N``
    times the model's intermediates.

    Example:
        >>> from torchskin.models import Lambertian
        >>> n = torch.tensor([[0.0, 0.0, 1.0]], dtype=torch.float64)
        >>> z = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
        >>> L = pixel_shading(Lambertian(albedo=1.0, dtype=torch.float64), {"albedo": torch.ones(1, dtype=torch.float64)},
        ...                   n, z[None], z)
        >>> round(float(L) * math.pi, 6)
        1.0
    """
    if lights.dim() == 3 and item is None:
        raise ValueError("item: per-item lights (B, N, 3) need the batch item of each pixel")
    N = lights.shape[-2]
    first = next(iter(params.values()), None)
    channels = first.shape[1] if first is not None and first.dim() == 2 else 0
    step = max(1, chunk // max(N * max(channels, 1), 1))
    half = math.pi / 2

    def block(n: Tensor, which: Tensor | None, *values: Tensor) -> Tensor:
        n = n[:, None, :]
        ls = lights[None] if which is None else lights[which]
        lit = (n * ls).sum(-1) > 1e-6
        ti, ts, ps = beckmann_angles(n, ls, view.expand_as(n))
        p = {k: v[:, None].to(normals.dtype) for k, v in zip(params, values)}
        d = Directions.from_angles(ti.clamp(0, half), ts.clamp(0, half), ps, check=False)
        if channels:
            d, lit = d.map(lambda t: t.unsqueeze(-1)), lit.unsqueeze(-1)
        L = model.evaluate(p, d)
        return torch.where(lit, L, torch.zeros_like(L))

    per_item = lights.dim() == 3
    graph = torch.is_grad_enabled() and (normals.requires_grad or any(v.requires_grad for v in params.values()))
    parts = []
    for s in range(0, normals.shape[0], step):
        args = (normals[s:s + step], item[s:s + step] if per_item else None,
                *(v[s:s + step] for v in params.values()))
        parts.append(checkpoint(block, *args, use_reentrant=False) if graph else block(*args))
    if not parts:
        return torch.zeros(0, N, *((channels,) if channels else ()), dtype=normals.dtype, device=normals.device)
    return torch.cat(parts)
