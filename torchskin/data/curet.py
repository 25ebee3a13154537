"""The CUReT BRDF database (Dana, van Ginneken, Nayar & Koenderink, ACM TOG 1999).

A CUReT folder holds ``table.txt`` (205 rows ``index θ_v φ_v θ_i φ_i``, radians,
sample frame) and per-sample BRDF rows (``sample v_1 … v_205``, sr⁻¹) in
``rbrdf.dat``/``gbrdf.dat``/``bbrdf.dat`` or their gray average ``abrdf.dat``;
``samples.tsv`` (number → name) is optional.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from ..errors import FileFormatError, UnknownSampleError
from ..measurements import Measurements
from ..geometry import from_sample_frame, is_specular
from ._text import read_table, read_text, require_file

CHANNEL_FILES = {"r": "rbrdf.dat", "g": "gbrdf.dat", "b": "bbrdf.dat"}


@dataclass(frozen=True)
class CuretDataset:
    """BRDF values ``(samples, channels, K)`` with their geometry.

    ``theta_i, theta_s, phi_s`` are Beckmann-frame angles ``(K,)``; ``specular``
    marks the mirror-direction measurements (found from the geometry).
    """

    root: Path
    sample_ids: tuple[int, ...]
    names: dict[int, str]
    channels: tuple[str, ...]
    brdf: Tensor
    theta_i: Tensor
    theta_s: Tensor
    phi_s: Tensor
    specular: Tensor

    def index(self, sample: int) -> int:
        try:
            return self.sample_ids.index(int(sample))
        except ValueError:
            raise UnknownSampleError(f"sample {sample} is not in {self.root} (have {self.sample_ids[0]}–"
                                     f"{self.sample_ids[-1]})") from None

    def measurements(self, *, exclude_specular: bool = True, samples=None) -> Measurements:
        """Radiance L = BRDF · cos θ_i as :class:`Measurements` ``(samples, channels, K)``."""
        keep = ~self.specular if exclude_specular else torch.ones_like(self.specular)
        rows = slice(None) if samples is None else [self.index(s) for s in samples]
        brdf = self.brdf[rows][..., keep]
        ti = self.theta_i[keep]
        return Measurements(ti, self.theta_s[keep], self.phi_s[keep], brdf * torch.cos(ti))


def _read_brdf(path: Path, k: int) -> tuple[np.ndarray, np.ndarray]:
    table = read_table(path, k + 1, "CUReT BRDF rows (sample number, then one value per table.txt row)")
    ids = table[:, 0]
    if not np.all(ids == np.round(ids)):
        raise FileFormatError(f"{path}: the first column must be integer sample numbers")
    return ids.astype(int), table[:, 1:]


def _read_names(path: Path) -> dict[int, str]:
    names = {}
    if path.is_file():
        for lineno, line in enumerate(read_text(path, "CUReT sample names").splitlines(), 1):
            if not line.strip() or lineno == 1 and line.lower().startswith("sample"):
                continue
            parts = line.split("\t", 1)
            if len(parts) != 2 or not parts[0].strip().isdigit():
                raise FileFormatError(f"{path}:{lineno}: expected 'number<TAB>name', got {line[:60]!r}")
            names[int(parts[0])] = parts[1].strip()
    return names


def load(root, dtype: torch.dtype = torch.float64) -> CuretDataset:
    """Load a CUReT folder; per-channel files are used when all three exist, else ``abrdf.dat``.

    Example (needs the data):
        >>> ds = load("data/curet")                 # doctest: +SKIP
        >>> ds.names[39], ds.measurements().radiance.shape   # doctest: +SKIP
        ('Human Skin', torch.Size([61, 1, 198]))
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"CUReT root: no such folder {root}")
    geom = read_table(require_file(root / "table.txt", "CUReT geometry"), 5, "table.txt rows (index θv φv θi φi)")
    k = geom.shape[0]
    if any((root / f).is_file() for f in CHANNEL_FILES.values()):
        missing = [f for f in CHANNEL_FILES.values() if not (root / f).is_file()]
        if missing:
            raise FileNotFoundError(f"CUReT root {root}: per-channel files incomplete, missing {missing}")
        channels = tuple(CHANNEL_FILES)
        reads = [_read_brdf(root / CHANNEL_FILES[c], k) for c in channels]
        ids = reads[0][0]
        if any(not np.array_equal(ids, r[0]) for r in reads):
            raise FileFormatError(f"{root}: the channel files list different samples")
        values = np.stack([r[1] for r in reads], 1)
    else:
        ids, vals = _read_brdf(require_file(root / "abrdf.dat", "CUReT BRDF (abrdf.dat or r/g/bbrdf.dat)"), k)
        channels, values = ("gray",), vals[:, None, :]
    t = torch.as_tensor(geom, dtype=dtype)
    ti, ts, ps = from_sample_frame(t[:, 1], t[:, 2], t[:, 3], t[:, 4])
    return CuretDataset(root=root, sample_ids=tuple(int(i) for i in ids), names=_read_names(root / "samples.tsv"),
                        channels=channels, brdf=torch.as_tensor(values, dtype=dtype), theta_i=ti, theta_s=ts,
                        phi_s=ps, specular=is_specular(ti, ts, ps))
