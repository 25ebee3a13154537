"""Parameter maps drawn for people: per parameter, the map, its standard error and where it is identifiable."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..io import save_figure


def _panel(fig, ax, image: np.ndarray, title: str, cmap: str, limits=None) -> None:
    shown = np.ma.masked_invalid(image)
    lo, hi = limits if limits is not None else (None, None)
    im = ax.imshow(shown, cmap=cmap, vmin=lo, vmax=hi, interpolation="nearest")
    ax.set_title(title, fontsize=9)
    ax.axis("off")
    fig.colorbar(im, ax=ax, shrink=0.8)


def _limits(values: np.ndarray) -> tuple[float, float] | None:
    v = values[np.isfinite(values)]
    return (float(np.percentile(v, 1)), float(np.percentile(v, 99))) if v.size else None


def maps_figure(path, maps, title: str = "") -> Path:
    """Draw ``maps`` (a :class:`torchskin.maps.ParameterMaps`: ``names``, ``params``, ``stderr``,
    ``status`` and ``identifiable(name)``) to ``path``: one row per fitted parameter with the map
    (colors clipped to its 1–99 % range), its standard error, and the pixels where it is
    identifiable (standard error below the map's spread), each with a color bar."""
    names = list(maps.names)
    H, W = maps.status.shape
    cell = 3.0
    fig = Figure(figsize=(3 * cell * max(1.0, W / H) + 1.5, cell * len(names) + 0.6), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(names), 3))
    fitted = maps.status == 0
    for row, name in zip(axes, names):
        value = np.where(fitted, maps.params[name], np.nan)
        se = np.where(fitted, maps.stderr[name], np.nan)
        _panel(fig, row[0], value, name, "viridis", _limits(value))
        _panel(fig, row[1], se, f"{name} standard error", "magma", _limits(se))
        ident = np.where(fitted, maps.identifiable(name).astype(float), np.nan)
        share = 100 * float(np.nansum(ident)) / max(1, int(fitted.sum()))
        _panel(fig, row[2], ident, f"{name} identifiable ({share:.0f} %)", "gray", (0.0, 1.0))
    if title:
        fig.suptitle(title)
    return save_figure(fig, path, dpi=90)
