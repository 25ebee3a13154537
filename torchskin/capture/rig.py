"""A synthetic light stage: an LED dome with spherical-gradient patterns, a camera with a
flash beside it, and linear polarizers on both (thesis ch. 4, SPEC §7).

Camera frame: x right, y up, z towards the camera; orthographic view along +z.
Intensities are normalized so that the cross-polarized images carry the full
diffuse radiance and the co-polarized flash image adds the specular lobe to it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor

from .._checks import check_finite, check_shape
from ..geometry import beckmann_angles
from ..models import Lambertian
from ..models.base import ScatteringModel
from ..models.directions import Directions
from ..optics.fresnel import unpolarized_from_cos

GRADIENTS = ("X", "Y", "Z", "Xc", "Yc", "Zc", "C")
FRAMES = GRADIENTS + ("flash_cross", "flash_co")


def icosphere(subdivisions: int = 2, dtype=torch.float64) -> Tensor:
    """Unit vertices of a geodesic sphere (12, 42, 162, 642… for 0, 1, 2, 3 subdivisions)."""
    t = (1 + math.sqrt(5)) / 2
    verts = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
             (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
             (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11),
             (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [tuple(c / math.sqrt(1 + t * t) for c in v) for v in verts]
    for _ in range(subdivisions):
        cache, new_faces = {}, []

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                p = [(x + y) / 2 for x, y in zip(verts[a], verts[b])]
                norm = math.sqrt(sum(c * c for c in p))
                verts.append(tuple(c / norm for c in p))
                cache[key] = len(verts) - 1
            return cache[key]

        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new_faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new_faces
    return torch.tensor(verts, dtype=dtype)


def fibonacci_sphere(count: int, dtype=torch.float64) -> Tensor:
    """``count`` nearly uniform unit directions over the whole sphere (a quadrature for the ideal stage)."""
    i = torch.arange(count, dtype=dtype) + 0.5
    z = 1 - 2 * i / count
    r = torch.sqrt((1 - z * z).clamp_min(0))
    phi = math.pi * (3 - math.sqrt(5)) * i
    return torch.stack((r * torch.cos(phi), r * torch.sin(phi), z), -1)


@dataclass
class LightStage:
    """LED directions (towards the LEDs), the solid angle each stands for, and the flash.

    ``dome`` builds the thesis's rig: 40 LEDs at geodesic-sphere vertices over the
    camera-facing hemisphere of a 1.58 m dome. The back half of the sphere is
    missing and the LEDs are discrete, which is what biases the normals.
    ``ideal`` covers the whole sphere.
    """

    led_directions: Tensor
    solid_angle: float
    diameter: float = 1.58
    flash_offset: tuple[float, float] = (0.05, 0.0)
    camera_distance: float = 1.0
    ideal_lambertian: bool = False

    @classmethod
    def dome(cls, count: int = 40, subdivisions: int = 2, min_z: float = 0.0, **kwargs) -> "LightStage":
        """``count`` LEDs at vertices of a geodesic sphere on the camera-facing cap z ≥ ``min_z``,
        spread evenly by farthest-point selection from the vertex on the camera axis; each
        stands for an equal share of the cap's solid angle 2π(1 − min_z)."""
        verts = icosphere(subdivisions)
        cand = verts[verts[:, 2] >= min_z - 1e-9]
        if not 0 < count <= cand.shape[0]:
            raise ValueError(f"count: expected 1…{cand.shape[0]} vertices on the cap for {subdivisions} "
                             f"subdivisions, got {count}")
        chosen = [int(cand[:, 2].argmax())]
        dist = torch.linalg.vector_norm(cand - cand[chosen[0]], dim=1)
        for _ in range(count - 1):
            nxt = int(dist.argmax())
            chosen.append(nxt)
            dist = torch.minimum(dist, torch.linalg.vector_norm(cand - cand[nxt], dim=1))
        return cls(cand[chosen], 2 * math.pi * (1 - min_z) / count, **kwargs)

    @classmethod
    def ideal(cls, samples: int = 2000, **kwargs) -> "LightStage":
        """Continuous full-sphere gradients: exact closed form for Lambertian shading, a
        ``samples``-point quadrature for any other model."""
        return cls(fibonacci_sphere(samples), 4 * math.pi / samples, ideal_lambertian=True, **kwargs)

    @property
    def flash_direction(self) -> Tensor:
        v = torch.tensor([*self.flash_offset, self.camera_distance], dtype=torch.float64)
        return v / torch.linalg.vector_norm(v)

    def pattern(self, name: str) -> Tensor:
        """Weights ``(N,)`` of the LEDs for a gradient pattern (SPEC §7)."""
        w = self.led_directions
        table = {"X": (1 + w[:, 0]) / 2, "Y": (1 + w[:, 1]) / 2, "Z": (1 + w[:, 2]) / 2,
                 "Xc": (1 - w[:, 0]) / 2, "Yc": (1 - w[:, 1]) / 2, "Zc": (1 - w[:, 2]) / 2,
                 "C": torch.ones_like(w[:, 0])}
        if name not in table:
            raise KeyError(f"pattern: expected one of {GRADIENTS}, got {name!r}")
        return table[name]


@dataclass(frozen=True)
class Specular:
    """The surface reflection the co-polarized flash image adds: a Beckmann microfacet lobe."""

    albedo: float = 0.08
    roughness: float = 0.3
    n: float = 1.38


@dataclass
class Capture:
    """Rendered frames ``(B, ch, H, W)`` by name (see ``FRAMES``), their ground-truth flows
    ``(B, 2, H, W)`` (frame(p) = aligned(p + flow(p))), the mask and the truth used."""

    images: dict[str, Tensor]
    flow: dict[str, Tensor]
    mask: Tensor
    truth: dict = field(default_factory=dict)


def _pixel_params(model: ScatteringModel, regions: Tensor | None, mask: Tensor) -> dict[str, Tensor]:
    """Physical parameters per masked pixel ``(P,)``."""
    phys = {k: v.detach() for k, v in model.physical().items()}
    bs = tuple(model.batch_shape)
    if bs == ():
        return {k: v.expand(int(mask.sum())) for k, v in phys.items()}
    if regions is not None:
        if len(bs) != 1:
            raise ValueError(f"model: with a region map, batch_shape must be (regions,), got {bs}")
        if int(regions.max()) >= bs[0] or int(regions.min()) < 0:
            raise ValueError(f"regions: labels must lie in [0, {bs[0]}) for the model's batch_shape")
        return {k: v[regions[mask[:, 0]]] for k, v in phys.items()}
    if bs == tuple(mask[:, 0].shape):
        return {k: v[mask[:, 0]] for k, v in phys.items()}
    raise ValueError(f"model: batch_shape {bs} is neither (), (regions,) with a region map, nor (B, H, W)")


def _shading(model, params, normals: Tensor, lights: Tensor, view: Tensor, chunk: int = 1 << 22) -> Tensor:
    """Model radiance ``(P, N)`` for per-pixel normals ``(P, 3)`` and light directions ``(N, 3)``."""
    P, N = normals.shape[0], lights.shape[0]
    out = torch.zeros(P, N, dtype=normals.dtype, device=normals.device)
    step = max(1, chunk // max(N, 1))
    for s in range(0, P, step):
        n = normals[s:s + step, None, :]
        lit = (n * lights[None]).sum(-1) > 1e-6
        ti, ts, ps = beckmann_angles(n, lights[None], view.expand_as(n))
        half = math.pi / 2
        p = {k: v[s:s + step, None].to(normals.dtype) for k, v in params.items()}
        d = Directions.from_angles(ti.clamp(0, half), ts.clamp(0, half), ps, check=False)
        L = model.evaluate(p, d)
        out[s:s + step] = torch.where(lit, L, torch.zeros_like(L))
    return out


def _specular(spec: Specular, normals: Tensor, light: Tensor, view: Tensor) -> Tensor:
    h = light + view
    h = h / torch.linalg.vector_norm(h)
    cos_h = (normals * h).sum(-1).clamp_min(1e-6)
    cos_v = (normals * view).sum(-1).clamp_min(1e-6)
    cos_l = (normals * light).sum(-1)
    tan2 = (1 - cos_h ** 2) / cos_h ** 2
    m2 = spec.roughness ** 2
    D = torch.exp(-tan2 / m2) / (math.pi * m2 * cos_h ** 4)
    fres = unpolarized_from_cos((h * view).sum().clamp(0, 1).expand_as(cos_h), torch.tensor(spec.n, dtype=h.dtype))
    return torch.where(cos_l > 0, spec.albedo * D * fres / (4 * cos_v), torch.zeros_like(cos_h))


def _flow(kind: str | None, magnitude: float, B: int, H: int, W: int, g: torch.Generator, dtype) -> Tensor:
    if kind is None or magnitude == 0:
        return torch.zeros(B, 2, H, W, dtype=dtype)
    ys, xs = torch.meshgrid(torch.arange(H, dtype=dtype), torch.arange(W, dtype=dtype), indexing="ij")
    if kind == "rigid":
        t = (torch.rand(B, 2, generator=g, dtype=dtype) * 2 - 1) * magnitude
        ang = (torch.rand(B, generator=g, dtype=dtype) * 2 - 1) * magnitude / (0.5 * max(H, W))
        cx, cy = (W - 1) / 2, (H - 1) / 2
        x0, y0 = xs - cx, ys - cy
        c, s = torch.cos(ang)[:, None, None], torch.sin(ang)[:, None, None]
        fx = c * x0 - s * y0 - x0 + t[:, 0, None, None]
        fy = s * x0 + c * y0 - y0 + t[:, 1, None, None]
        return torch.stack((fx, fy), 1)
    if kind == "nonrigid":
        coarse = (torch.rand(B, 2, 4, 4, generator=g, dtype=dtype) * 2 - 1) * magnitude
        return F.interpolate(coarse, size=(H, W), mode="bicubic", align_corners=True)
    raise ValueError(f"motion: expected None, 'rigid' or 'nonrigid', got {kind!r}")


def _warp(image: Tensor, flow: Tensor) -> Tensor:
    from kornia.geometry.transform import remap

    B, _, H, W = image.shape
    ys, xs = torch.meshgrid(torch.arange(H, dtype=image.dtype, device=image.device),
                            torch.arange(W, dtype=image.dtype, device=image.device), indexing="ij")
    return remap(image, xs + flow[:, 0], ys + flow[:, 1], mode="bilinear", padding_mode="border",
                 align_corners=True)


def render_capture(stage: LightStage, normals: Tensor, albedo: Tensor, mask: Tensor | None = None,
                   model: ScatteringModel | None = None, regions: Tensor | None = None,
                   specular: Specular | None = Specular(), flash_transform: tuple[Tensor, Tensor] | None = None,
                   flash_falloff: float = 0.0, read_noise: float = 0.0, shot_noise: float = 0.0,
                   motion: str | None = None, motion_pixels: float = 0.0, seed: int = 0) -> Capture:
    """Render a light-stage capture of ``B`` subjects.

    Args:
        normals: ``(B, 3, H, W)`` unit normals (camera frame).
        albedo: ``(B, ch, H, W)`` colour that multiplies the model's shading.
        mask: ``(B, 1, H, W)``; default: pixels with a unit normal facing the camera.
        model: scattering model for the diffuse (cross-polarized) shading; default
            Lambertian (albedo 1). Parameters: ``batch_shape ()`` everywhere,
            ``(R,)`` with ``regions (B, H, W)`` labels, or ``(B, H, W)`` per pixel.
        specular: the lobe added to the co-polarized flash image (None: none).
        flash_transform: ``(M (3, 3), b (3,))``: flash images become M·I + b
            (the LED-to-flash colour difference; eq 4.9 recovers T = M⁻¹, c = −M⁻¹b).
        flash_falloff: flash intensity × 1/(1 + k r²), r the distance from the image
            centre in half-widths.
        read_noise, shot_noise: Gaussian noise σ² = read² + shot·I.
        motion: ``"rigid"`` or ``"nonrigid"`` per frame (``C`` stays the reference),
            up to ``motion_pixels``.
        seed: all randomness (noise, motion).

    Returns:
        :class:`Capture`.
    """
    check_shape(normals, "normals", ndim=4, last=(3, None, None))
    check_finite(normals, "normals")
    check_shape(albedo, "albedo", ndim=4)
    B, _, H, W = normals.shape
    if albedo.shape[0] != B or albedo.shape[-2:] != (H, W):
        raise ValueError(f"albedo: expected (B={B}, ch, {H}, {W}), got {tuple(albedo.shape)}")
    dtype = normals.dtype
    if mask is None:
        mask = (torch.linalg.vector_norm(normals, dim=1, keepdim=True) > 0.5) & (normals[:, 2:3] > 0)
    mask = mask.bool()
    g = torch.Generator().manual_seed(seed)
    n_pix = normals.permute(0, 2, 3, 1)[mask[:, 0]]                         # (P, 3)
    view = torch.tensor([0.0, 0.0, 1.0], dtype=dtype)
    leds = stage.led_directions.to(dtype)
    images: dict[str, Tensor] = {}
    closed_form = model is None and stage.ideal_lambertian
    if model is None:
        model, regions = Lambertian(albedo=1.0, dtype=dtype), None
    params = _pixel_params(model, regions, mask)
    if closed_form:
        # the full-sphere integrals of SPEC §7: X = ρ/2 (1 + 2 n_x / 3), X̂ = ρ/2 (1 − 2 n_x / 3), C = ρ
        for name in GRADIENTS:
            if name == "C":
                images[name] = albedo * mask
                continue
            axis = "XYZ".index(name[0])
            sign = -1.0 if name.endswith("c") else 1.0
            images[name] = albedo * (1 + sign * 2 * normals[:, axis:axis + 1] / 3) / 2 * mask
    else:
        shade = _shading(model, params, n_pix, leds, view)                    # (P, N)
        for name in GRADIENTS:
            per_pixel = shade @ (stage.pattern(name).to(dtype) * stage.solid_angle)
            img = torch.zeros(B, H, W, dtype=dtype)
            img[mask[:, 0]] = per_pixel
            images[name] = albedo * img.unsqueeze(1)
    # flash frames
    flash = stage.flash_direction.to(dtype)
    diffuse = torch.zeros(B, H, W, dtype=dtype)
    diffuse[mask[:, 0]] = _shading(model, params, n_pix, flash[None], view)[:, 0]
    spec = torch.zeros(B, H, W, dtype=dtype)
    if specular is not None:
        spec[mask[:, 0]] = _specular(specular, n_pix, flash, view)
    falloff = torch.ones(1, 1, H, W, dtype=dtype)
    if flash_falloff:
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, H, dtype=dtype), torch.linspace(-1, 1, W, dtype=dtype),
                                indexing="ij")
        falloff = (1 / (1 + flash_falloff * (xs ** 2 + ys ** 2)))[None, None]
    cross = albedo * diffuse.unsqueeze(1) * falloff
    co = cross + spec.unsqueeze(1) * falloff * mask
    if flash_transform is not None:
        M, b = (torch.as_tensor(t, dtype=dtype) for t in flash_transform)
        if albedo.shape[1] != 3 or M.shape != (3, 3) or b.shape != (3,):
            raise ValueError("flash_transform: needs RGB images, a (3, 3) matrix and a (3,) offset")
        cross = (torch.einsum("ij,bjhw->bihw", M, cross) + b[None, :, None, None]) * mask
        co = (torch.einsum("ij,bjhw->bihw", M, co) + b[None, :, None, None]) * mask
    images["flash_cross"], images["flash_co"] = cross, co
    # motion, then noise
    flows = {}
    for name in FRAMES:
        flows[name] = torch.zeros(B, 2, H, W, dtype=dtype) if name == "C" else \
            _flow(motion, motion_pixels, B, H, W, g, dtype)
        if name != "C" and motion is not None and motion_pixels:
            images[name] = _warp(images[name], flows[name])
    if read_noise or shot_noise:
        for name in FRAMES:
            img = images[name]
            sigma = torch.sqrt(read_noise ** 2 + shot_noise * img.clamp_min(0))
            images[name] = img + sigma * torch.randn(img.shape, generator=g, dtype=dtype)
    truth = {"normals": normals, "albedo": albedo, "mask": mask, "led_directions": leds,
             "flash_direction": flash, "params": {k: v.detach() for k, v in model.physical().items()},
             "regions": regions, "specular": specular, "flash_transform": flash_transform,
             "flash_falloff": flash_falloff, "read_noise": read_noise, "shot_noise": shot_noise,
             "motion": motion, "seed": seed}
    return Capture(images, flows, mask, truth)
