"""The age study's typed results: parameter–age correlations and classification scores, each a
frozen row, gathered in a collection looked up by key. A value that does not apply is NaN (a
number) or None (anything else); :meth:`records` gives the rows of the CSV files."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Iterator, Sequence


@dataclass(frozen=True)
class CorrelationRow:
    """Pearson r and two-tailed p of one parameter of one model with age, over the ``n`` fitted
    curves of one channel and one category value (category ``all``, value ``all``: the whole cohort)."""

    model: str
    parameter: str
    channel: str
    category: str
    value: str
    n: int
    r: float
    p: float


@dataclass(frozen=True)
class SubjectCorrelation:
    """Pearson r and two-tailed p of one parameter with age over the ``n`` subjects with a fitted
    value, each subject's regions and channels averaged first (the honest sample size)."""

    model: str
    parameter: str
    n: int
    r: float
    p: float


@dataclass(frozen=True)
class Correlations:
    """The rows of :func:`~torchskin.studies.age.statistics.correlations`, in their order, looked
    up by (model, parameter, channel, category, value); ``subjects``: per model, its roughness's
    :class:`SubjectCorrelation`.

    Example:
        >>> rows = Correlations([CorrelationRow("m", "slope", "R", "all", "all", 8, 0.5, 0.2)])
        >>> rows.get("m", "slope", "R").r, rows.get("m", "slope", "G")
        (0.5, None)
    """

    rows: Sequence[CorrelationRow]
    subjects: dict[str, SubjectCorrelation] = field(default_factory=dict)
    _index: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "rows", tuple(self.rows))
        object.__setattr__(self, "_index", {(r.model, r.parameter, r.channel, r.category, r.value): r
                                            for r in self.rows})

    def __iter__(self) -> Iterator[CorrelationRow]:
        return iter(self.rows)

    def __len__(self) -> int:
        return len(self.rows)

    def get(self, model: str, parameter: str, channel: str, category: str = "all",
            value: str = "all") -> CorrelationRow | None:
        """The row of one table cell, or None."""
        return self._index.get((model, parameter, channel, category, value))

    def values(self, category: str) -> list[str]:
        """The values of ``category`` that have rows, sorted."""
        return sorted({r.value for r in self.rows if r.category == category})

    def records(self) -> list[dict]:
        """The rows of ``correlations.csv``."""
        return [dataclasses.asdict(r) for r in self.rows]


@dataclass(frozen=True)
class ClassificationRow:
    """One score of one age-classification task of one model's features.

    ``p_permutation`` is None where no permutation test ran; ``excluded`` (the honest protocol's
    parameters left out as not identifiable, each ``parameter: reason``) is None for the thesis's
    protocol, which chooses no features.
    """

    protocol: str
    task: str
    model: str
    features: str
    metric: str
    value: float
    baseline: float
    p_permutation: float | None = None
    excluded: tuple[str, ...] | None = None

    def record(self) -> dict:
        """The row of ``classification.csv``."""
        row = dataclasses.asdict(self)
        row["excluded"] = None if self.excluded is None else "; ".join(self.excluded)
        return row


@dataclass(frozen=True)
class HonestFeatures:
    """The honest protocol's features of one model: the parameters chosen, and ``parameter: reason``
    for each configured one left out as not identifiable."""

    chosen: tuple[str, ...]
    excluded: tuple[str, ...]


@dataclass(frozen=True)
class Classification:
    """The rows of :func:`~torchskin.studies.age.classification.classify`, in their order, looked up
    by protocol: the thesis's by (model, features, task), the honest one's by (model, task, metric);
    ``features``: the honest protocol's :class:`HonestFeatures` of every model with fitted parameters.

    Example:
        >>> rows = Classification([ClassificationRow("thesis", "mean", "m", "slope:R", "accuracy", 0.7, 0.6)])
        >>> rows.thesis("m", "slope:R").value, rows.honest("m", "20v30", "accuracy")
        (0.7, None)
    """

    rows: Sequence[ClassificationRow]
    features: dict[str, HonestFeatures] = field(default_factory=dict)
    _thesis: dict = field(init=False, repr=False, compare=False)
    _honest: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "rows", tuple(self.rows))
        object.__setattr__(self, "_thesis", {(r.model, r.features, r.task): r for r in self.rows
                                             if r.protocol == "thesis"})
        object.__setattr__(self, "_honest", {(r.model, r.task, r.metric): r for r in self.rows
                                             if r.protocol == "honest"})

    def __iter__(self) -> Iterator[ClassificationRow]:
        return iter(self.rows)

    def __len__(self) -> int:
        return len(self.rows)

    def thesis(self, model: str, features: str, task: str = "mean") -> ClassificationRow | None:
        """The thesis protocol's accuracy of ``model``'s ``features`` (``parameter:channel``) on ``task``."""
        return self._thesis.get((model, features, task))

    def honest(self, model: str, task: str, metric: str) -> ClassificationRow | None:
        """The honest protocol's ``metric`` of ``model`` on ``task`` (``20v30`` …, ``age_regression``)."""
        return self._honest.get((model, task, metric))

    def select(self, protocol: str, *, task: str | None = None, metric: str | None = None) -> list[ClassificationRow]:
        """The rows of ``protocol`` (and of ``task``, ``metric`` where given), in their order."""
        return [r for r in self.rows if r.protocol == protocol and task in (None, r.task)
                and metric in (None, r.metric)]

    def records(self) -> list[dict]:
        """The rows of ``classification.csv``."""
        return [r.record() for r in self.rows]
