"""The epoch metrics of the joint module's validation and test stages."""
from __future__ import annotations

import torch
from torch import nn
from torchmetrics import MeanAbsoluteError, MeanMetric
from torchmetrics.classification import MulticlassAccuracy

from ..faces.age_groups import AGE_GROUPS


def stage_metrics() -> nn.ModuleDict:
    """The epoch metrics of one stage (torchmetrics: pooled over batches and, under DDP, over ranks).

    ``balanced_accuracy`` is the macro-averaged recall over the study's age groups (conventions: Faces and age; torchmetrics'
    ``MulticlassAccuracy(average="macro")``): a group neither present nor predicted is left out,
    one predicted but absent counts with recall 0. ``mae`` is in years; ``delta_rms`` the mean
    Δ_RMS per curve, ``render_loss`` the mean rendering loss per subject.
    """
    metrics = nn.ModuleDict({"balanced_accuracy": MulticlassAccuracy(len(AGE_GROUPS), average="macro"),
                             "mae": MeanAbsoluteError(), "delta_rms": MeanMetric(), "render_loss": MeanMetric()})
    for m in metrics.values():
        m.set_dtype(torch.float64)
    return metrics
