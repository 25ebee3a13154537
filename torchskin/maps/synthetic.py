"""Synthetic multi-light captures with planted parameter maps, to check a per-pixel fit against."""
from __future__ import annotations

import torch
from torch import Tensor

from ..capture.light_capture import LightCapture
from ..capture.stage import LightStage
from ..data.photometric import sphere_normals
from ..models import build_model
from .curves import pixel_angles


def render_light_capture(normals: Tensor, mask: Tensor, lights: Tensor, model: str, planted: dict[str, Tensor],
                         noise: float = 0.01, seed: int = 0, albedo: Tensor | float = 0.5) -> LightCapture:
    """Render ``model`` with per-pixel parameters ``planted`` (``(H, W)`` maps; those the model lacks
    are ignored, the rest at the model's defaults) on ``normals (3, H, W)`` within ``mask (H, W)``
    under distant ``lights (N, 3)``, seen by the orthographic camera along −z, as frames
    ``(N, 1, H, W)`` float64:
    ``albedo`` × radiance (0 below a pixel's horizon), with Gaussian noise of standard deviation
    ``noise`` × the value. No cast shadows. The capture carries the normals."""
    H, W = mask.shape
    lights = lights.double() / torch.linalg.vector_norm(lights.double(), dim=1, keepdim=True)
    pix = torch.nonzero(mask.flatten()).flatten()
    n = normals.double().reshape(3, H * W)[:, pix].T
    m = build_model(model, batch_shape=(pix.numel(),), dtype=torch.float64)
    m.set(**{k: v.double().flatten()[pix] for k, v in planted.items() if k in m.parameter_names()})
    ti, ts, ps = pixel_angles(n, lights)
    lit = ti < torch.pi / 2
    with torch.no_grad():
        L = m(ti.clamp(max=torch.pi / 2), ts.clamp(max=torch.pi / 2), ps)
    rho = torch.as_tensor(albedo, dtype=torch.float64)
    rho = rho.flatten()[pix].unsqueeze(1) if rho.dim() else rho
    L = torch.where(lit, rho * L, torch.zeros_like(L))
    g = torch.Generator().manual_seed(seed)
    L = L * (1 + noise * torch.randn(L.shape, generator=g, dtype=torch.float64))
    frames = torch.zeros(lights.shape[0], H * W, dtype=torch.float64)
    frames[:, pix] = L.T
    return LightCapture(frames.reshape(-1, 1, H, W), lights, mask.bool(), normals.double() * mask,
                        tuple(f"light_{i:03d}" for i in range(lights.shape[0])), None)


def smooth_map(mask: Tensor, low: float, high: float, waves: float = 1.5) -> Tensor:
    """A smooth ``(H, W)`` map between ``low`` and ``high``: a product of sines over the image."""
    H, W = mask.shape
    y = torch.linspace(0, 1, H, dtype=torch.float64).unsqueeze(1)
    x = torch.linspace(0, 1, W, dtype=torch.float64).unsqueeze(0)
    t = (torch.sin(torch.pi * waves * x + 0.3) * torch.cos(torch.pi * waves * y - 0.2) + 1) / 2
    return low + (high - low) * t


def sphere_capture(size: int = 24, lights: int = 40, noise: float = 0.01, seed: int = 0,
                   model: str = "absorptive-exponential") -> tuple[LightCapture, dict[str, Tensor]]:
    """A sphere of ``size`` × ``size`` pixels under ``lights`` LEDs of the dome
    (:meth:`~torchskin.capture.LightStage.dome`), with a smooth planted slope map (0.2–0.6), β 0.7,
    absorption 0.3 and n 1.37; returns the capture and the planted maps."""
    normals, mask = sphere_normals(size)
    planted = {"slope": smooth_map(mask, 0.2, 0.6), "beta": torch.full((size, size), 0.7, dtype=torch.float64),
               "absorption": torch.full((size, size), 0.3, dtype=torch.float64),
               "n": torch.full((size, size), 1.37, dtype=torch.float64)}
    stage = LightStage.dome(count=lights)
    return render_light_capture(normals, mask, stage.led_directions, model, planted, noise, seed), planted
