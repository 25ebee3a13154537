"""The face-age study's protocol (thesis ch. 5, conventions: Faces and age), defined once and read by
every part of the study: the age groups and their pairs, Table 5.1, the angle binning of the curves,
the models compared, the default features, the colour channels and the significance level.

Example:
    >>> AGE_GROUP_PAIRS[:3], AGE_GROUP_EDGES
    (((20, 30), (20, 40), (20, 50)), (30, 40, 50))
    >>> BINS, [round(math.degrees(float(t)), 6) for t in bin_centers()[:2]]
    (35, [1.0, 3.0])
"""
from __future__ import annotations

import math
from itertools import combinations

import torch
from torch import Tensor

from .models.registry import THESIS_MODELS

# thesis Table 5.1's groups (19–29, 30–39, 40–49, 50 and over), named as §5.6 pairs them (20 v 30, …)
AGE_GROUPS = (20, 30, 40, 50)
# Table 5.1's ages of each group, youngest and oldest (None: open-ended)
AGE_RANGES = ((19, 29), (30, 39), (40, 49), (50, None))
# the youngest age of every group but the first: an age below an edge belongs to an earlier group
AGE_GROUP_EDGES = tuple(lo for lo, _ in AGE_RANGES[1:])
# the §5.6 classification tasks: every pair of groups, younger first
AGE_GROUP_PAIRS = tuple(combinations(AGE_GROUPS, 2))
# each group's ages as a table's column names them
AGE_LABELS = tuple(f"{lo}–{hi}" if hi else f"{lo} +" for lo, hi in AGE_RANGES)

# Table 5.1: subjects per age group (AGE_RANGES) × gender, and skin type × gender × cosmetics
TABLE_5_1_AGES = {"M": (9, 7, 1, 6), "F": (14, 6, 4, 1)}
TABLE_5_1_SKIN = {  # skin type: (male, male with cream, female, female with make-up/cream)
    2: (4, 0, 2, 3), 3: (9, 1, 3, 5), 4: (6, 0, 6, 6), 5: (2, 1, 0, 0)}

# the curves (§5.2): θ from 0 to 70° (the thesis drops steeper angles) in 2° bins
BIN_WIDTH_DEG = 2.0
MAX_ANGLE_DEG = 70.0
BINS = round(MAX_ANGLE_DEG / BIN_WIDTH_DEG)

# the models the study compares, in the order of the thesis's chapter 5 tables
STUDY_MODELS = THESIS_MODELS
# the parameters the classification reads by default (``slope`` stands for a model's roughness)
DEFAULT_FEATURES = ("slope", "beta", "absorption")
# the colour channels of a curve
RGB = ("R", "G", "B")
# the p-value below which a correlation or a classification counts as significant
SIGNIFICANCE = 0.05


def bin_centers(bins: int = BINS, max_angle_deg: float = MAX_ANGLE_DEG, *, dtype: torch.dtype = torch.float64,
                device=None) -> Tensor:
    """The centres of ``bins`` equal angle bins over ``[0, max_angle_deg]``, in radians, shape ``(bins,)``.

    Example:
        >>> [round(math.degrees(float(t)), 6) for t in bin_centers(4, 40.0)]
        [5.0, 15.0, 25.0, 35.0]
    """
    return (torch.arange(bins, dtype=dtype, device=device) + 0.5) * (math.radians(max_angle_deg) / bins)
