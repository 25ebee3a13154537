"""Parameter maps: what a per-pixel fit returns and writes (``maps.npz``, ``report.md``)."""
from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# status codes of maps.npz's ``status``: its index in this tuple
STATUS = ("ok", "no_data", "masked")


@dataclass
class ParameterMaps:
    """One ``(H, W)`` float64 map per fitted parameter (``params``, NaN where not fitted), its
    standard errors (``stderr``), Δ_RMS (eq 3.16, ``delta_rms``), ``status`` ``(H, W)`` int8 codes
    (:data:`STATUS`: 0 ok, 1 no_data — in the mask, but without a usable normal or with too few
    usable lights, 2 masked — outside the mask), ``normals (H, W, 3)`` and ``mask (H, W)``; ``counts``
    of samples (total, usable, and left out for each reason), ``seconds`` the fit took, ``prior``
    (None, or how the maps were pooled) and ``notes``."""

    model: str
    params: dict[str, np.ndarray]
    stderr: dict[str, np.ndarray]
    delta_rms: np.ndarray
    status: np.ndarray
    normals: np.ndarray
    mask: np.ndarray
    counts: dict[str, int]
    seconds: float = float("nan")
    prior: str | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.params)

    def status_counts(self) -> dict[str, int]:
        return {s: int((self.status == i).sum()) for i, s in enumerate(STATUS)}

    def spread(self, name: str) -> float:
        """The map's spread over its fitted pixels: the standard deviation of ``params[name]``."""
        values = self.params[name][self.status == 0]
        values = values[np.isfinite(values)]
        return float(values.std()) if values.size > 1 else float("nan")

    def identifiable(self, name: str) -> np.ndarray:
        """``(H, W)`` bool: the fitted pixels whose standard error is below the map's spread."""
        se = self.stderr[name]
        return (self.status == 0) & np.isfinite(se) & (se < self.spread(name))

    def arrays(self) -> dict[str, np.ndarray]:
        """What ``maps.npz`` holds: every map by parameter name, ``<name>_stderr``, ``delta_rms``,
        ``status``, ``normals`` and ``mask``."""
        out = dict(self.params)
        out.update({f"{k}_stderr": v for k, v in self.stderr.items()})
        out.update(delta_rms=self.delta_rms, status=self.status, normals=self.normals, mask=self.mask)
        return out

    def save(self, path) -> Path:
        """Write :meth:`arrays` as ``.npz``, atomically."""
        from ..io import atomic_path

        buf = io.BytesIO()
        np.savez_compressed(buf, **self.arrays())
        with atomic_path(path) as tmp:
            Path(tmp).write_bytes(buf.getvalue())
        return Path(path)

    def report(self, source: str = "") -> str:
        """A short Markdown report: the pixels, the samples used and left out, each map's median,
        median standard error, spread and identifiable share."""
        H, W = self.status.shape
        st, c = self.status_counts(), self.counts
        lines = [f"# Parameter maps of {source or 'a capture'}", "",
                 f"Model `{self.model}`, {H} × {W} pixels: {st['ok']} fitted, {st['no_data']} no_data "
                 f"(in the mask, too few usable lights or no normal), {st['masked']} outside the mask"
                 + (f"; {self.seconds:.1f} s." if np.isfinite(self.seconds) else "."), "",
                 f"Samples of the pixels fitted (in the mask, with a usable normal): {c.get('total', 0)}, of which {c.get('usable', 0)} used; left out: "
                 f"{c.get('horizon', 0)} below the horizon, {c.get('saturated', 0)} saturated, "
                 f"{c.get('shadowed', 0)} shadowed.", ""]
        if self.prior:
            lines += [f"Spatial prior: {self.prior}.", ""]
        lines += ["| parameter | median | median stderr | spread (sd) | identifiable |", "|---|---|---|---|---|"]
        ok = self.status == 0
        for name in self.names:
            v, se = self.params[name][ok], self.stderr[name][ok]
            share = self.identifiable(name).sum() / max(1, ok.sum())
            lines.append(f"| {name} | {_median(v):.4g} | {_median(se):.3g} | {self.spread(name):.3g} | "
                         f"{100 * share:.0f} % |")
        lines += ["", "Identifiable: a fitted pixel whose standard error is below the map's spread. Files: "
                  "`maps.npz` (one (H, W) array per parameter, `<name>_stderr`, `delta_rms`, `status` with codes "
                  + ", ".join(f"{i} {s}" for i, s in enumerate(STATUS)) + ", `normals`, `mask`), `maps.png`."]
        lines += [f"- {n}" for n in self.notes]
        return "\n".join(lines) + "\n"


def _median(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else float("nan")
