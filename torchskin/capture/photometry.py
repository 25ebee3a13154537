"""Normals and albedo from photometric captures: spherical gradients (Ma et al. 2007, conventions: Spherical gradient illumination)
and classic least-squares photometric stereo (Woodham 1980)."""
from __future__ import annotations

import torch
from torch import Tensor

from .._checks import as_tensor, check_finite, check_shape
from ..geometry import beckmann_angles


def _image(name: str, x, ndim: int = 4) -> Tensor:
    t = as_tensor(x, name)
    check_shape(t, name, ndim=ndim)
    return check_finite(t, name)


def _unit(v: Tensor, dim: int) -> tuple[Tensor, Tensor]:
    norm = torch.linalg.vector_norm(v, dim=dim, keepdim=True)
    return v / norm.clamp_min(1e-12), norm


def spherical_gradient_normals(X, Y, Z, Xc=None, Yc=None, Zc=None, C=None, mask=None,
                               min_intensity: float = 1e-3) -> tuple[Tensor, Tensor, Tensor]:
    """Normals and albedo from spherical-gradient images.

    With the complements (X̂, Ŷ, Ẑ) the **complement form** n ∝ (X − X̂, Y − Ŷ, Z − Ẑ),
    albedo = X + X̂ (or C when given) is used; otherwise the **ratio form**
    n ∝ (2X/C − 1, 2Y/C − 1, 2Z/C − 1), albedo = C, which needs C.

    Color: the normal is shared by all channels, so the per-channel difference
    vectors are summed before normalizing (each channel votes with its own
    signal strength, which favors the brightest channel of skin, red); albedo
    stays per channel.

    Args:
        X, Y, Z, Xc, Yc, Zc, C: images ``(B, ch, H, W)``.
        mask: optional ``(B, 1, H, W)`` pixels to use.
        min_intensity: pixels whose total albedo (summed over channels) is below
            this are marked invalid instead of given a normal.

    Returns:
        ``normals (B, 3, H, W)`` (zero where invalid), ``albedo (B, ch, H, W)`` and
        ``valid (B, 1, H, W)``.

    Example:
        >>> n = torch.tensor([0.0, 0.6, 0.8]).view(1, 3, 1, 1); rho = 0.5
        >>> g = [rho / 2 * (1 + 2 * n[:, i:i + 1] / 3) for i in range(3)]
        >>> gc = [rho / 2 * (1 - 2 * n[:, i:i + 1] / 3) for i in range(3)]
        >>> normals, albedo, valid = spherical_gradient_normals(*g, *gc)
        >>> [round(v, 4) for v in normals.flatten().tolist()], round(float(albedo), 4)
        ([0.0, 0.6, 0.8], 0.5)
    """
    X, Y, Z = (_image(n, v) for n, v in (("X", X), ("Y", Y), ("Z", Z)))
    comps = [Xc, Yc, Zc]
    if any(c is not None for c in comps) and not all(c is not None for c in comps):
        raise ValueError("Xc, Yc, Zc: give all three complements or none")
    if C is not None:
        C = _image("C", C)
    if comps[0] is not None:
        Xc, Yc, Zc = (_image(n, v) for n, v in (("Xc", Xc), ("Yc", Yc), ("Zc", Zc)))
        for name, t in (("Y", Y), ("Z", Z), ("Xc", Xc), ("Yc", Yc), ("Zc", Zc)):
            if t.shape != X.shape:
                raise ValueError(f"{name}: expected the shape of X {tuple(X.shape)}, got {tuple(t.shape)}")
        vec = torch.stack([(X - Xc).sum(1), (Y - Yc).sum(1), (Z - Zc).sum(1)], 1)
        albedo = C if C is not None else X + Xc
    else:
        if C is None:
            raise ValueError("C: the ratio form (no complements) needs the constant-illumination image")
        # (2X/C − 1) weighted by each channel's C, i.e. 2X − C: no division by dark pixels
        vec = torch.stack([(2 * X - C).sum(1), (2 * Y - C).sum(1), (2 * Z - C).sum(1)], 1)
        albedo = C
    normals, length = _unit(vec, 1)
    valid = (albedo.sum(1, keepdim=True) > min_intensity) & (length > 1e-9)
    if mask is not None:
        valid = valid & _image("mask", mask).bool()
    return normals * valid, albedo * valid, valid


def photometric_stereo(images, lights, mask=None, shadow: float = 0.02, highlight: float = 0.98,
                       min_lights: int = 3) -> tuple[Tensor, Tensor, Tensor]:
    """Least-squares photometric stereo under distant lights, rejecting shadows and highlights.

    Per pixel, lights whose gray intensity is below ``shadow`` × the pixel's
    brightest value (attached/cast shadows) or above ``highlight`` (saturation,
    specular highlights; images in [0, 1]) are dropped; the scaled normal
    g = ρ n solves the remaining equations I = L g in the least-squares sense.

    Args:
        images: ``(B, N, ch, H, W)`` for ``N`` lights.
        lights: ``(N, 3)`` directions towards the lights (normalized here).
        mask: optional ``(B, 1, H, W)``.

    Returns:
        ``normals (B, 3, H, W)``, ``albedo (B, ch, H, W)``, ``valid (B, 1, H, W)``
        (at least ``min_lights`` lights kept and a non-degenerate system).
    """
    I = _image("images", images, ndim=5)
    L = check_shape(as_tensor(lights, "lights", like=I), "lights", ndim=2, last=(3,))
    if L.shape[0] != I.shape[1]:
        raise ValueError(f"lights: {L.shape[0]} directions for {I.shape[1]} images")
    L, _ = _unit(L, -1)
    B, N, ch, H, W = I.shape
    gray = I.mean(2)                                                  # (B, N, H, W)
    peak = gray.amax(1, keepdim=True)
    w = ((gray > shadow * peak) & (I.amax(2) < highlight)).to(I.dtype)
    # normal equations per pixel: (Lᵀ W L) g = Lᵀ W I
    A = torch.einsum("bnhw,ni,nj->bhwij", w, L, L)
    rhs = torch.einsum("bnhw,ni,bnhw->bhwi", w, L, gray)
    count = w.sum(1)
    eye = torch.eye(3, dtype=I.dtype, device=I.device)
    det_ok = torch.linalg.det(A).abs() > 1e-8
    g = torch.linalg.solve(A + (~det_ok)[..., None, None] * eye, rhs.unsqueeze(-1)).squeeze(-1)
    g = g.permute(0, 3, 1, 2)                                         # (B, 3, H, W)
    normals, rho = _unit(g, 1)
    valid = (count >= min_lights).unsqueeze(1) & det_ok.unsqueeze(1) & (rho > 1e-9)
    if mask is not None:
        valid = valid & _image("mask", mask).bool()
    shading = torch.einsum("ni,bihw->bnhw", L, normals).clamp_min(0) * w   # (B, N, H, W)
    albedo = (I * shading.unsqueeze(2)).sum(1) / (shading ** 2).sum(1).unsqueeze(1).clamp_min(1e-12)
    return normals * valid, albedo * valid, valid


def render_diffuse(normals, albedo, light_dir, model=None, view_dir=(0.0, 0.0, 1.0)) -> Tensor:
    """Re-render ``(B, ch, H, W)`` under one distant light (a flash-like target image).

    Lambertian shading ρ max(0, n·l) by default; with ``model`` (a scattering
    model of ``batch_shape`` ``()``), ρ times its radiance at the pixel's
    Beckmann angles for that light and the view direction.
    """
    n = _image("normals", normals)
    rho = _image("albedo", albedo)
    check_shape(n, "normals", last=(3, None, None))
    l = as_tensor(light_dir, "light_dir", like=n).reshape(3)
    l = l / torch.linalg.vector_norm(l).clamp_min(1e-12)
    if model is None:
        shade = torch.einsum("i,bihw->bhw", l, n).clamp_min(0).unsqueeze(1)
        return rho * shade
    v = as_tensor(view_dir, "view_dir", like=n).reshape(3)
    nv = n.permute(0, 2, 3, 1)                                          # (B, H, W, 3)
    lit = (nv * l).sum(-1) > 0
    visible = (nv * v).sum(-1) > 0
    ok = lit & visible & (torch.linalg.vector_norm(nv, dim=-1) > 0.5)
    ti, ts, ps = beckmann_angles(nv[ok], l.expand_as(nv[ok]), v.expand_as(nv[ok]))
    shade = torch.zeros(nv.shape[:-1], dtype=n.dtype, device=n.device)
    shade[ok] = model(ti.clamp(max=torch.pi / 2), ts.clamp(max=torch.pi / 2), ps).to(n.dtype)
    return rho * shade.unsqueeze(1)


def angular_error(normals: Tensor, reference: Tensor, valid: Tensor) -> Tensor:
    """Angles in degrees between ``(B, 3, H, W)`` normal maps at the ``valid (B, 1, H, W)`` pixels (a flat tensor)."""
    cos = (normals * reference).sum(1).clamp(-1, 1)
    return torch.rad2deg(torch.acos(cos))[valid[:, 0].bool()]
