"""Figures, one module per subject, each drawn on a :class:`matplotlib.figure.Figure` (no pyplot
state) and written atomically by :func:`torchskin.io.save_figure`.

- :mod:`.models`: the thesis's Figure 3.6, from the models alone;
- :mod:`.normals`: normal maps drawn for people;
- :mod:`.maps`: per-pixel parameter maps (:mod:`torchskin.maps`);
- :mod:`.curet`: the CUReT comparison (Figs 3.12–3.14);
- :mod:`.age`: the age study (Figs 5.2–5.9).

The figures sit above the data and the fitting and below the studies, which call them.
"""
from .models import figure_3_6
from .normals import normal_map_figure

__all__ = ["figure_3_6", "normal_map_figure"]
