"""Reading whitespace tables with line-numbered errors."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def require_file(path: Path, what: str) -> Path:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what}: no such file {path}")
    return path


def read_table(path: Path, columns: int, what: str) -> np.ndarray:
    """Rows of exactly ``columns`` numbers; blank lines and ``#`` comments skipped."""
    rows = []
    with open(path) as fh:
        for lineno, line in enumerate(fh, 1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            fields = text.split()
            if len(fields) != columns:
                raise ValueError(f"{path}:{lineno}: {what}: expected {columns} columns, got {len(fields)}")
            try:
                rows.append([float(f) for f in fields])
            except ValueError:
                raise ValueError(f"{path}:{lineno}: {what}: not a number in {text[:60]!r}") from None
    if not rows:
        raise ValueError(f"{path}: {what}: the file holds no rows")
    return np.asarray(rows, dtype=np.float64)
