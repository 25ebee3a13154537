"""What a fit returns."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from ..models.base import ScatteringModel


@dataclass
class FitResult:
    """Fitted parameters and diagnostics, every tensor shaped like the data's batch.

    ``delta_rms`` is the thesis's eq 3.16 exactly as printed (100/K outside the
    root); ``rmse`` is the ordinary root-mean-square error of the same
    normalized residuals. Both, and the fit, use every valid point (``num_points``
    per curve: finite, non-zero weight, of any sign); χ²/ν divides by the data and
    uses only the points with data > 0 (``chi2_points``). ``stderr`` is infinite
    for a parameter the data do not determine; fixed parameters have error 0.
    ``summaries`` holds the model's well-determined combinations of parameters; ``bounds`` the fit
    range of every free parameter.
    Curves a Ctrl-C kept the fit from reaching have status ``"interrupted"`` and
    NaN parameters and metrics.
    """

    model_name: str
    method: str
    normalization: str
    params: dict[str, Tensor]
    stderr: dict[str, Tensor]
    at_bound: dict[str, Tensor]
    delta_rms: Tensor
    rmse: Tensor
    chi2_dof: Tensor
    sse: Tensor
    num_points: Tensor
    chi2_points: Tensor
    status: np.ndarray
    model: ScatteringModel
    prediction: Tensor
    data: Tensor
    valid: Tensor
    free: tuple[str, ...]
    condition: Tensor
    scale: Tensor | None = None
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    summaries: dict[str, Tensor] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    interrupted: bool = False

    @property
    def batch_shape(self) -> torch.Size:
        return self.delta_rms.shape

    def identifiable(self) -> dict[str, Tensor]:
        """Per free parameter: True where its standard error is finite."""
        return {k: torch.isfinite(self.stderr[k]) for k in self.free}

    def to_records(self) -> list[dict]:
        """One dict per curve: index, status, metrics, each parameter with its error and bound flag."""
        rows = []
        flat = lambda t: t.reshape(-1).tolist()
        cols = {"delta_rms": flat(self.delta_rms), "rmse": flat(self.rmse), "chi2_dof": flat(self.chi2_dof),
                "num_points": flat(self.num_points), "chi2_points": flat(self.chi2_points)}
        for k, v in self.params.items():
            cols[k] = flat(v)
            cols[f"{k}_stderr"] = flat(self.stderr[k])
            cols[f"{k}_at_bound"] = flat(self.at_bound[k])
        for k, v in self.summaries.items():
            cols[k] = flat(v)
        index = list(np.ndindex(*self.batch_shape)) if len(self.batch_shape) else [()]
        status = self.status.reshape(-1).tolist()
        for i, idx in enumerate(index):
            row = {"index": idx, "model": self.model_name, "status": status[i]}
            row.update({k: v[i] for k, v in cols.items()})
            rows.append(row)
        return rows

    def to_frame(self):
        """The records as a pandas DataFrame (needs pandas; see :meth:`to_records` otherwise)."""
        try:
            import pandas as pd
        except ImportError as exc:
            raise ImportError("to_frame() needs pandas, which torchskin does not install: "
                              "`pip install pandas`, or use to_records() for a list of dicts") from exc
        return pd.DataFrame(self.to_records())

    def summary(self, index=None, max_rows: int = 20) -> str:
        """A readable block for one curve (``index`` into the batch), or a table of all curves.

        With ``index=None`` a one-curve result prints its block and a many-curve
        result a table of its first ``max_rows`` curves (status, Δ_RMS, free parameters).
        """
        n = int(np.prod(self.batch_shape)) if len(self.batch_shape) else 1
        if index is None and n == 1:
            index = (0,) * len(self.batch_shape)
        if index is None:
            return self._table(max_rows)
        status = self.status[index]
        if not isinstance(status, str):
            raise IndexError(f"index {index!r} selects {np.size(status)} curves of batch shape "
                             f"{tuple(self.batch_shape)}; give one index per batch dimension")
        lines = [f"{self.model_name} ({self.normalization} normalization, {self.method}): "
                 f"status {status}, Δ_RMS (eq 3.16) = {float(self.delta_rms[index]):.4f}, "
                 f"RMSE = {float(self.rmse[index]):.5f}, χ²/ν = {float(self.chi2_dof[index]):.5f} "
                 f"({int(self.num_points[index])} points, χ² over {int(self.chi2_points[index])})"]
        for k, v in self.params.items():
            se = float(self.stderr[k][index])
            tag = " (fixed)" if k not in self.free and se == 0 else ""
            tag += " [at bound]" if bool(self.at_bound[k][index]) else ""
            lines.append(f"  {k:12s} = {float(v[index]):.5f} ± {se:.5f}{tag}")
        for k, v in self.summaries.items():
            lines.append(f"  {k:12s} = {float(v[index]):.5f} (derived)")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)

    def _table(self, max_rows: int) -> str:
        rows = self.to_records()
        names = list(self.free)
        head = f"{'index':>12s} {'status':>14s} {'delta_rms':>10s} " + " ".join(f"{k:>10.10s}" for k in names)
        lines = [f"{self.model_name} ({self.normalization} normalization, {self.method}), "
                 f"{len(rows)} curves of batch shape {tuple(self.batch_shape)}:", head]
        for r in rows[:max_rows]:
            lines.append(f"{str(r['index']):>12s} {r['status']:>14s} {r['delta_rms']:10.4f} "
                         + " ".join(f"{r[k]:10.4f}" for k in names))
        if len(rows) > max_rows:
            lines.append(f"… {len(rows) - max_rows} more; summary(index) shows one curve in full")
        counts = {s: int((self.status == s).sum()) for s in np.unique(self.status)}
        lines.append("status: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)
