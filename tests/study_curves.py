"""A cohort of radiance curves with planted parameters, rendered straight from a model (no images),
for the study's fast tests: ages follow Table 5.1's age groups, slope rises with age."""
import math

import numpy as np
import torch

from torchskin.faces.face_shape import REGION_NAMES as REGIONS
from torchskin.measurements import Measurements
from torchskin.models import build_model, study_policy
from torchskin.protocol import AGE_RANGES, RGB as CHANNELS, TABLE_5_1_AGES


def planted_curves(subjects=48, slope_per_decade=0.04, noise=0.003, seed=0, model="absorptive-exponential"):
    """Curves ``(subjects, 4, 3, K)`` in retro-reflection (θ_i = θ_s, φ_s = π), θ = 1…69° in 2° bins.

    Returns (measurements, subjects, ages, covariates, truth rows).
    """
    rng = np.random.default_rng(seed)
    # Table 5.1's group sizes (23, 13, 5, 7 of 48), scaled to ``subjects``; the open-ended group up to 65
    table = np.array(TABLE_5_1_AGES["M"]) + np.array(TABLE_5_1_AGES["F"])
    sizes = np.round(table * subjects / table.sum()).astype(int)
    sizes[0] += subjects - sizes.sum()
    ages = np.concatenate([rng.integers(lo, (65 if hi is None else hi) + 1, n)
                           for (lo, hi), n in zip(AGE_RANGES, sizes)]).astype(float)
    S, R, C = subjects, len(REGIONS), len(CHANNELS)
    subject_slope = 0.25 + slope_per_decade * (ages - 20) / 10 + rng.normal(0, 0.03, S)
    slope = subject_slope[:, None, None] + rng.normal(0, 0.01, (S, R, 1)) + np.array([0.0, 0.01, 0.02])
    beta = rng.uniform(0.4, 0.8, (S, R, 1)) + np.zeros((1, 1, C))
    absorption = rng.uniform(0.1, 0.5, (S, 1, 1)) + np.array([0.0, 0.1, 0.2]) + np.zeros((1, R, 1))
    truth = {"slope": slope, "beta": beta, "absorption": absorption}
    m = build_model(model, batch_shape=(S, R, C), dtype=torch.float64)
    m.set(**{k: torch.as_tensor(v) for k, v in truth.items()}, **study_policy(model).fixed)
    theta = torch.deg2rad(torch.arange(1.0, 70.0, 2.0, dtype=torch.float64))
    phi = torch.full_like(theta, math.pi)
    with torch.no_grad():
        clean = m(theta, theta, phi)
    g = torch.Generator().manual_seed(seed)
    scale = torch.as_tensor(rng.uniform(50, 200, (S, R, C)))[..., None]
    radiance = clean * scale * (1 + noise * torch.randn(clean.shape, generator=g, dtype=torch.float64))
    data = Measurements(theta, theta, phi, radiance)
    names = tuple(f"s{i:02d}" for i in range(S))
    covariates = {"gender": ["M" if i % 2 else "F" for i in range(S)],
                  "skin_type": [str(2 + i % 4) for i in range(S)],
                  "cosmetics": ["yes" if i % 4 == 0 else "no" for i in range(S)]}
    rows = [{"subject": names[s], "region": REGIONS[r], "channel": CHANNELS[c],
             **{k: float(v[s, r, c]) for k, v in truth.items()}}
            for s in range(S) for r in range(R) for c in range(C)]
    return data, names, ages, covariates, rows


def noisy_flash_curves(curves=24, seed=1):
    """``theta (35,)`` and ``(curves, 35)`` flash curves (θ_i = θ_s, φ_s = π, 0–70° in 2° bins) of the
    absorptive Exponential model, slope 0.2–0.7, β 0.2–0.8, a 0–0.5, n at its default, 1 % noise (float64)."""
    g = torch.Generator().manual_seed(seed)
    theta = (torch.arange(35, dtype=torch.float64) + 0.5) * math.radians(2.0)
    m = build_model("absorptive-exponential", batch_shape=(curves,), dtype=torch.float64)
    m.set(slope=0.2 + 0.5 * torch.rand(curves, generator=g, dtype=torch.float64),
          beta=0.2 + 0.6 * torch.rand(curves, generator=g, dtype=torch.float64),
          absorption=0.5 * torch.rand(curves, generator=g, dtype=torch.float64))
    with torch.no_grad():
        y = m(theta, theta, torch.full_like(theta, math.pi))
    return theta, y * (1 + 0.01 * torch.randn(y.shape, generator=g, dtype=torch.float64))
