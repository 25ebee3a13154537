"""``checker.yaml``: a color chart placed by hand, for charts the detector misses (partly hidden, small,
or of a kind ``cv2.mcc`` does not know), read into the patch labels that
:func:`~torchskin.align.align_capture` takes as ``checker``.

::

    # checker.yaml, beside the frames (pixels: x right, y down, from the top-left corner)
    patches:
      - box: [x0, y0, x1, y1]          # a patch's box (corners included), or
      - center: [x, y]                 # its center, with
        size: 8                        # the side of the square around it, in pixels (default 8)
        color: [0.18, 0.18, 0.18]      # each patch: its reference color (linear RGB, 0…1)

At least 5 patches: the chart gives the affine color transform of eqs 4.9–4.13 (12
coefficients) and the flash's fall-off, 3 colors per patch (4 patches fit the transform exactly
at any fall-off and cannot tell it). The alignment measures each patch in ``C`` and in the flash
frame (:func:`~torchskin.align.chart.chart_falloff`); the reference colors are checked and
returned with the labels, for calibrating the results' colors.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor

from ..errors import InputError
from .chart import MIN_PATCHES

NAME = "checker.yaml"


@dataclass(frozen=True)
class CheckerFile:
    """A hand-placed chart: ``labels (H, W)`` long (patch index, −1 off the chart) and ``colors (N, 3)``
    the patches' reference colors, in file order."""

    labels: Tensor
    colors: Tensor


def _numbers(value, count: int, what: str, path: Path) -> list[float]:
    ok = isinstance(value, (list, tuple)) and len(value) == count and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    if not ok:
        raise InputError(f"{path}: {what}: expected {count} numbers, got {value!r}")
    return [float(v) for v in value]


def _box(entry: dict, i: int, path: Path) -> tuple[int, int, int, int]:
    if ("box" in entry) == ("center" in entry):
        raise InputError(f"{path}: patch {i}: expected either box [x0, y0, x1, y1] or center [x, y], got {entry!r}")
    if "box" in entry:
        x0, y0, x1, y1 = _numbers(entry["box"], 4, f"patch {i} box", path)
    else:
        x, y = _numbers(entry["center"], 2, f"patch {i} center", path)
        size = _numbers([entry.get("size", 8)], 1, f"patch {i} size", path)[0]
        if size < 1:
            raise InputError(f"{path}: patch {i} size: expected at least 1 pixel, got {size}")
        x0, y0 = round(x - (size - 1) / 2), round(y - (size - 1) / 2)
        return x0, y0, x0 + round(size) - 1, y0 + round(size) - 1
    return round(x0), round(y0), round(x1), round(y1)


def read_checker_file(path: str | os.PathLike, size: tuple[int, int]) -> CheckerFile | None:
    """The chart of ``checker.yaml`` (``path`` the file, or the capture folder holding it) for frames
    of ``size (H, W)``; None when a folder holds no such file.

    Raises:
        FileNotFoundError: ``path`` is neither a file nor a folder.
        ValueError: not valid YAML, unknown keys, a patch without a box or center, a box outside the
            frame or overlapping another, a color not three numbers in [0, 1], fewer than 5 patches.

    Example:
        >>> import tempfile, pathlib
        >>> folder = pathlib.Path(tempfile.mkdtemp())
        >>> rows = "".join(f"  - {{center: [{4 + 8 * i}, 4], size: 4, color: [0.{i + 1}, 0.2, 0.3]}}\\n"
        ...                for i in range(5))
        >>> _ = (folder / NAME).write_text("patches:\\n" + rows)
        >>> chart = read_checker_file(folder, (8, 40))
        >>> chart.labels[4].tolist()[:12], tuple(chart.colors.shape)
        ([-1, -1, 0, 0, 0, 0, -1, -1, -1, -1, 1, 1], (5, 3))
    """
    import yaml

    path = Path(path)
    if path.is_dir():
        path = path / NAME
        if not path.is_file():
            return None
    elif not path.is_file():
        raise FileNotFoundError(f"checker: no such file or folder {path}")
    try:
        spec = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid UTF-8 YAML ({exc})") from None
    if not isinstance(spec, dict) or set(spec) != {"patches"} or not isinstance(spec["patches"], list):
        raise InputError(f"{path}: expected one key, patches: a list of patches, got {spec!r:.80}")
    H, W = size
    labels = torch.full((H, W), -1, dtype=torch.long)
    colors = []
    for i, entry in enumerate(spec["patches"]):
        unknown = set(entry) - {"box", "center", "size", "color"} if isinstance(entry, dict) else {"?"}
        if unknown:
            raise InputError(f"{path}: patch {i}: expected keys box or center (and size), color; got {entry!r}")
        x0, y0, x1, y1 = _box(entry, i, path)
        if not (0 <= x0 <= x1 < W and 0 <= y0 <= y1 < H):
            raise InputError(f"{path}: patch {i}: box ({x0}, {y0})–({x1}, {y1}) is not inside the {W} × {H} frame")
        if bool((labels[y0:y1 + 1, x0:x1 + 1] >= 0).any()):
            raise InputError(f"{path}: patch {i} overlaps an earlier patch")
        labels[y0:y1 + 1, x0:x1 + 1] = i
        color = _numbers(entry.get("color"), 3, f"patch {i} color", path)
        if not all(0 <= c <= 1 for c in color):
            raise InputError(f"{path}: patch {i} color: expected linear RGB in [0, 1], got {color}")
        colors.append(color)
    if len(colors) < MIN_PATCHES:
        raise InputError(f"{path}: {len(colors)} patch(es); a chart needs at least {MIN_PATCHES}, 3 colors each for "
                         "the color transform's 12 coefficients and the fall-off")
    return CheckerFile(labels, torch.tensor(colors, dtype=torch.float64))
