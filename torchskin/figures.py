"""Figures of the thesis drawn from the torch models."""
from __future__ import annotations

import math
from pathlib import Path

import torch

from .io import save_figure
from .models import AbsorptiveRaghebHancock

# Figure 3.6's caption: parameters of Ragheb & Hancock's paper, φ_s = 0 (forward plane)
FIG_3_6 = {
    "exponential": dict(beta=0.66, slope=0.15, sub_slope=0.95, n=1.37),
    "gaussian": dict(beta=0.56, slope=0.13, sub_slope=1.0, n=1.37),
}


def figure_3_6(path: str | Path, absorptions=(0.0, 0.25, 0.40), theta_i_deg=(0, 15, 30, 45, 60, 75)) -> Path:
    """Radiance against θ_s for several θ_i: rows a = 0 (R–H), 0.25, 0.40; columns Exponential, Gaussian."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    theta_s = torch.linspace(0, math.pi / 2, 361, dtype=torch.float64)
    theta_i = torch.tensor(theta_i_deg, dtype=torch.float64).deg2rad().unsqueeze(-1)
    fig, axes = plt.subplots(len(absorptions), 2, figsize=(10, 3.2 * len(absorptions)), squeeze=False)
    for col, corr in enumerate(("exponential", "gaussian")):
        model = AbsorptiveRaghebHancock(corr, batch_shape=(len(theta_i_deg),), tie_slopes=False, dtype=torch.float64)
        for row, a in enumerate(absorptions):
            model.set(absorption=a, **FIG_3_6[corr])
            with torch.no_grad():
                L = model(theta_i, theta_s, torch.zeros_like(theta_s))
            ax = axes[row][col]
            for k, deg in enumerate(theta_i_deg):
                ax.plot(theta_s.rad2deg().numpy(), L[k].numpy(), label=f"θi = {deg}°")
            p = FIG_3_6[corr]
            ax.set_title(f"{corr.capitalize()}, a = {a:g}  (β={p['beta']}, σ/T={p['slope']}, "
                         f"σ'/T'={p['sub_slope']}, n={p['n']})", fontsize=9)
            ax.set_xlabel("θs (degrees), φs = 0")
            ax.set_ylabel("radiance Lo")
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle("Thesis Figure 3.6: R–H (a = 0) and the absorptive model")
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
