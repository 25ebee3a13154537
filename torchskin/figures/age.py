"""The age study's figures (thesis Figs 5.2–5.9).

``fits`` is the study's :class:`~torchskin.studies.age.CohortFits` (models, subjects, regions,
channels and one :class:`~torchskin.fitting.FitResult` per model).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure

from ..correlation import pearson
from ..io import save_figure
from ..models import MODEL_LABELS
from ..protocol import AGE_GROUP_EDGES, SIGNIFICANCE

REGION_COLORS = {"forehead": "tab:blue", "left_cheek": "tab:orange", "right_cheek": "tab:green", "nose": "tab:red"}


def _panels(size: tuple[float, float], rows: int, cols: int, *, left: float = 0.65, top: float = 0.55,
            bottom: float = 0.5, wgap: float = 0.65, hgap: float = 0.75) -> Figure:
    """A figure of ``size`` inches holding a ``rows`` × ``cols`` grid at fixed margins and gaps (inches):
    room for tick labels, an axis label and a title per panel and a title over all. A constrained
    layout would find the same room by drawing every panel's text twice, which costs more than the plot
    (and so would a title placed automatically: the panels' titles are set at ``y=1``, where it puts them)."""
    width, height = size
    panel_w = (width - left - 0.15 - wgap * (cols - 1)) / cols
    panel_h = (height - top - bottom - hgap * (rows - 1)) / rows
    fig = Figure(figsize=size)
    fig.subplots_adjust(left=left / width, right=1 - 0.15 / width, bottom=bottom / height, top=1 - top / height,
                        wspace=wgap / panel_w, hspace=hgap / panel_h)
    return fig


def _suptitle(fig: Figure, text: str) -> None:
    """The title over all panels, a tenth of an inch below the top edge (within :func:`_panels`' top margin)."""
    fig.suptitle(text, fontsize=10, y=1 - 0.1 / fig.get_figheight(), va="top")


def delta_rms_histogram(fits, path) -> Path:
    """Δ_RMS (eq 3.16 as printed) of every curve, one histogram per model (like Fig 5.2)."""
    models = list(fits.models)
    cols = min(4, len(models))
    rows = -(-len(models) // cols)
    fig = _panels((3.2 * cols, 2.6 * rows + 0.3), rows, cols, left=0.6, top=0.5, hgap=0.9)
    grid = fig.subplots(rows, cols, squeeze=False)
    axes = grid.ravel()
    for ax in axes[len(models):]:
        ax.set_visible(False)
    for ax, m in zip(axes, models):
        res = fits.results[m]
        d = res.delta_rms.detach().cpu().double().numpy()[res.status == "ok"]
        d = d[np.isfinite(d)]
        ax.hist(d, bins=30, color="tab:blue")
        ax.set_title(f"{MODEL_LABELS.get(m, m)}\nmedian {np.median(d):.3f}" if d.size else MODEL_LABELS.get(m, m),
                     fontsize=9, y=1.0)
        ax.set_xlabel("Δ_RMS (eq 3.16)")
    for row in grid:
        row[0].set_ylabel("curves")
    return save_figure(fig, path, dpi=100)


def subject_fits(fits, theta_deg: np.ndarray, subject: int, path, title: str = "") -> Path:
    """One subject's normalized curves and every model's prediction, per region and channel (like Fig 5.3).

    ``theta_deg``: the curves' angles, ``(subjects, regions, channels, K)``.
    """
    models = list(fits.models)
    C = len(fits.channels)
    fig = _panels((3.4 * C, 2.3 * len(models) + 0.4), len(models), C, left=0.75, top=0.6, hgap=0.45)
    axes = fig.subplots(len(models), C, squeeze=False, sharex=True)
    for i, m in enumerate(models):
        res = fits.results[m]
        for c, ch in enumerate(fits.channels):
            ax = axes[i, c]
            for r, region in enumerate(fits.regions):
                ok = res.valid[subject, r, c].cpu().numpy()
                th = np.asarray(theta_deg[subject, r, c], dtype=float)
                col = REGION_COLORS.get(region, None)
                ax.plot(th[ok], res.data[subject, r, c].detach().cpu().numpy()[ok], ".", ms=3, color=col,
                        label=region if i == 0 and c == 0 else None)
                ax.plot(th[ok], res.prediction[subject, r, c].detach().cpu().numpy()[ok], "-", lw=1, color=col)
            dr = float(res.delta_rms[subject, :, c].mean())
            ax.set_title(f"{MODEL_LABELS.get(m, m)} [{ch}]: mean Δ_RMS {dr:.3f}", fontsize=8, y=1.0)
            if c == 0:
                ax.set_ylabel("normalized L")
    for c in range(C):
        axes[-1, c].set_xlabel("θ (degrees)")
    axes[0, 0].legend(fontsize=6)
    _suptitle(fig, title or f"subject {fits.subjects[subject]}: data (dots) and fits (lines)")
    return save_figure(fig, path, dpi=100)


def parameter_age(fits, ages, model: str, path, parameters=None, held: dict | None = None) -> Path:
    """Every fitted parameter of ``model`` against age, per channel, with its regression line and r
    (like Figs 5.4–5.9); one point per (subject, region). A panel without r says why (the value
    in every fit, for a parameter not fitted apart); ``held`` (``{parameter: value}``) is named in the title."""
    names = list(parameters or fits.fitted_parameters(model))
    C = len(fits.channels)
    fig = _panels((3.3 * C, 2.6 * max(1, len(names)) + 0.4), max(1, len(names)), C)
    axes = fig.subplots(max(1, len(names)), C, squeeze=False)
    ages = np.asarray(ages, dtype=float)
    x_all = np.repeat(ages[:, None], len(fits.regions), 1)
    for i, p in enumerate(names):
        v = fits.values(model, p)
        for c, ch in enumerate(fits.channels):
            ax = axes[i, c]
            y = v[:, :, c]
            ok = np.isfinite(y)
            ax.plot(x_all[ok], y[ok], ".", ms=3, color="tab:blue")
            r, pv = pearson(x_all, y)
            if np.isfinite(r):
                slope, icpt = np.polyfit(x_all[ok], y[ok], 1)
                xs = np.array([x_all[ok].min(), x_all[ok].max()])
                ax.plot(xs, slope * xs + icpt, "k:", lw=1.2)
            mark = " *" if np.isfinite(pv) and pv < SIGNIFICANCE else ""
            if np.isfinite(r):
                label = f"r = {r:.3f}{mark}"
            else:
                label = ("too few fitted curves" if ok.sum() <= 2 else f"{y[ok][0]:.3g} in every fit"
                         if np.ptp(y[ok]) == 0 else "one age only")
            ax.set_title(f"{p} [{ch}]: {label}", fontsize=9, y=1.0)
            ax.set_xlabel("age")
    extra = "; " + ", ".join(f"{k} held at {v:g}" for k, v in held.items()) if held else ""
    _suptitle(fig, f"{MODEL_LABELS.get(model, model)}: parameters against age (* p < {SIGNIFICANCE:g}){extra}")
    return save_figure(fig, path, dpi=100)


def regions_on_face(image: np.ndarray, labels: np.ndarray, regions, path, title: str = "") -> Path:
    """The region labels (1…len(regions)) drawn over a face image ``(H, W)`` or ``(H, W, 3)``."""
    image = np.asarray(image, dtype=float)
    labels = np.asarray(labels)
    fig = Figure(figsize=(4, 4.4))
    ax = fig.subplots()
    scale = np.nanmax(image) if np.isfinite(image).any() and np.nanmax(image) > 0 else 1.0
    ax.imshow(np.clip(image / scale, 0, 1), cmap="gray" if image.ndim == 2 else None)
    overlay = np.zeros((*labels.shape, 4))
    for i, region in enumerate(regions, start=1):
        overlay[labels == i] = to_rgba(REGION_COLORS.get(region, "tab:purple"), 0.45)
        ys, xs = np.nonzero(labels == i)
        if ys.size:
            ax.text(xs.mean(), ys.mean(), region.replace("_", " "), ha="center", va="center", fontsize=7,
                    color="white")
    ax.imshow(overlay)
    ax.axis("off")
    ax.set_title(title or "regions", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path, dpi=100)


def age_histogram(ages, genders, path) -> Path:
    """The cohort's ages, stacked by gender, with the age-group edges of the study (conventions: Faces and age)."""
    ages = np.asarray(ages, dtype=float)
    genders = np.asarray([str(g) for g in genders]) if genders is not None else np.full(ages.shape, "all")
    fig = Figure(figsize=(5, 3))
    ax = fig.subplots()
    bins = np.arange(np.floor(ages.min() / 5) * 5, np.ceil(ages.max() / 5) * 5 + 5, 5)
    kinds = sorted(set(genders))
    ax.hist([ages[genders == k] for k in kinds], bins=bins, stacked=True, label=kinds)
    for edge in AGE_GROUP_EDGES:
        ax.axvline(edge, color="k", lw=0.8, ls=":")
    ax.set_xlabel(f"age (dotted: group edges {', '.join(map(str, AGE_GROUP_EDGES))})")
    ax.set_ylabel("subjects")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path, dpi=100)
