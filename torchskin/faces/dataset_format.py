"""The face-capture dataset format (thesis §5.1), and the checks of its ``subjects.csv`` rows and ``dataset.yaml``.

::

    DATASET/
      subjects.csv   subject,age,gender,skin_type,cosmetics[,extra columns → covariates]
      dataset.yaml   optional, the keys of META_KEYS (any other key is an error):
                     flash_direction [x, y, z] (default [0, 0, 1]), bit_depth 8 | 16 | npy, notes,
                     encoding srgb | linear | gamma:<g>, or a mapping frame name → encoding with
                     an optional ``default`` (default: srgb for 8-bit files, linear for 16-bit and float),
                     exposure normalize | refuse (frames whose EXIF exposures differ: scaled to
                     flash_cross's, or refused; default normalize; a tag one frame carries and
                     another lacks is refused), synthetic (a cohort's settings)
      <subject>/X Y Z Xc Yc Zc C      gradient frames (required unless normals is given)
      <subject>/flash_cross           cross-polarized flash frame (required)
      <subject>/flash_co              optional co-polarized flash frame
      <subject>/normals               optional normal map: PNG n = 2·v/max − 1, .npy the vectors
      <subject>/mask                  optional skin mask (non-zero = skin)
      <subject>/regions               optional labels 0 none, 1 forehead, 2 left cheek, 3 right cheek, 4 nose

Each frame is ``<name>.png`` (8/16 bit), ``.tif``/``.tiff``, ``.jpg``/``.jpeg`` (8 bit, sRGB), a RAW
camera file (``.dng``/``.arw``/``.cr2``/``.nef``, with ``torchskin[raw]``) or ``.npy`` (float,
``(H, W)`` or ``(H, W, ch)``, RGB; integer ``.npy`` frames are refused, having no defined scale).
Frames are decoded to linear light by their encoding. All files of one subject share one size.
Every file is read and written by :mod:`torchskin.data.images`. Text files are UTF-8.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

from ..capture.stage import FLASH, GRADIENTS
from ..data.images import RAW_SUFFIXES, check_encoding
from ..errors import DatasetError
from .dataset_exposure import EXPOSURE_MODES
from .dataset_files import require_regular
from .face_shape import REGION_NAMES

MAPS = ("normals", "mask", "regions")
FILE_NAMES = GRADIENTS + FLASH + MAPS
EXTENSIONS = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".npy") + RAW_SUFFIXES
META_KEYS = ("flash_direction", "bit_depth", "notes", "encoding", "exposure", "synthetic")
REQUIRED_COLUMNS = ("subject", "age", "gender", "skin_type", "cosmetics")
# the largest region label: one per region, 0 for none
MAX_LABEL = len(REGION_NAMES)
MAX_AGE = 150


def parse_row(row: Mapping[str, str], line: int, path: Path) -> dict:
    """One ``subjects.csv`` row (strings) → typed values, or a :class:`DatasetError` naming ``path`` and ``line``."""
    subject = row["subject"]
    where = f"line {line}"

    def bad(problem):
        return DatasetError(f"{where}: {problem}", subject, path)

    try:
        age = float(row["age"])
    except ValueError:
        raise bad(f"age {row['age']!r} is not a number") from None
    if not math.isfinite(age) or not 0 <= age <= MAX_AGE:
        raise bad(f"age {row['age']!r}: expected years in 0…{MAX_AGE}")
    gender = row["gender"].upper()
    if gender not in ("M", "F"):
        raise bad(f"gender {row['gender']!r}: expected M or F")
    try:
        skin = int(row["skin_type"])
    except ValueError:
        raise bad(f"skin_type {row['skin_type']!r} is not a whole number") from None
    if not 1 <= skin <= 6:
        raise bad(f"skin_type {skin}: expected a Fitzpatrick type 1–6")
    cosmetics = row["cosmetics"].lower()
    if cosmetics not in ("yes", "no"):
        raise bad(f"cosmetics {row['cosmetics']!r}: expected yes or no")
    extra = {k: v for k, v in row.items() if k not in REQUIRED_COLUMNS}
    return {"subject": subject, "age": age, "gender": gender, "skin_type": skin, "cosmetics": cosmetics, **extra}


def read_utf8(path: Path) -> str:
    """A text file of the dataset, or a :class:`DatasetError` naming it and its encoding problem."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DatasetError(f"cannot read ({exc.strerror})", file=path) from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DatasetError(f"not UTF-8 text: byte 0x{raw[exc.start]:02x} at byte offset {exc.start} (Latin-1 or "
                           "another 8-bit encoding?); save the file as UTF-8", file=path) from None


def _check_flash_direction(v, path: Path) -> list[float]:
    ok = isinstance(v, (list, tuple)) and len(v) == 3 and all(
        isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v)
    if not ok or math.hypot(*v) == 0:
        raise DatasetError(f"flash_direction: expected three numbers [x, y, z], not all zero, got {v!r}", file=path)
    return [float(c) for c in v]


def _check_encodings(v, path: Path) -> dict[str, str]:
    """``encoding`` → frame name (or ``default``) → encoding."""
    spec = v if isinstance(v, dict) else {"default": v}
    unknown = [k for k in spec if k != "default" and k not in GRADIENTS + FLASH]
    if unknown:
        raise DatasetError(f"encoding: unknown frame name(s) {unknown}; expected 'default' or one of "
                           f"{', '.join(GRADIENTS + FLASH)}", file=path)
    try:
        return {str(k): check_encoding(e, f"encoding of {k}") for k, e in spec.items()}
    except ValueError as exc:
        raise DatasetError(str(exc), file=path) from None


def _read_meta(path: Path) -> dict:
    require_regular(path, "dataset.yaml")
    if not path.is_file():
        return {}
    import yaml

    try:
        meta = yaml.safe_load(read_utf8(path)) or {}
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" line {mark.line + 1}" if mark is not None else ""
        raise DatasetError(f"not valid YAML{line}: {getattr(exc, 'problem', exc)}", file=path) from None
    if not isinstance(meta, dict):
        raise DatasetError("expected a mapping of settings", file=path)
    unknown = [k for k in meta if k not in META_KEYS]
    if unknown:
        raise DatasetError(f"unknown key(s) {unknown}; expected some of {', '.join(META_KEYS)}", file=path)
    if "flash_direction" in meta:
        meta["flash_direction"] = _check_flash_direction(meta["flash_direction"], path)
    if "bit_depth" in meta and (isinstance(meta["bit_depth"], bool) or meta["bit_depth"] not in (8, 16, "npy")):
        raise DatasetError(f"bit_depth: expected 8, 16 or npy, got {meta['bit_depth']!r}", file=path)
    if "encoding" in meta:
        meta["encoding"] = _check_encodings(meta["encoding"], path)
    if meta.get("exposure", "normalize") not in EXPOSURE_MODES:
        raise DatasetError(f"exposure: expected normalize or refuse, got {meta['exposure']!r}", file=path)
    return meta
