"""The face-capture dataset format (thesis §5.1): reading with validation, writing atomically.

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

import csv
import glob
import io
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Mapping, Sequence

import numpy as np
import torch
from torch import Tensor

from ..capture.stage import GRADIENTS
from ..data.images import (RAW_SUFFIXES, FrameError, UndecodableImageError, check_encoding, decode_frame,
                           from_linear, read_array, write_array, write_npy)
from ..errors import DatasetError
from .dataset_exposure import EXPOSURE_MODES, exposure_factors
from .dataset_files import find_frames, missing_subjects_csv, nfc, require_regular, subject_folders

FLASH = ("flash_cross", "flash_co")
MAPS = ("normals", "mask", "regions")
FILE_NAMES = GRADIENTS + FLASH + MAPS
EXTENSIONS = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".npy") + RAW_SUFFIXES
META_KEYS = ("flash_direction", "bit_depth", "notes", "encoding", "exposure", "synthetic")
REQUIRED_COLUMNS = ("subject", "age", "gender", "skin_type", "cosmetics")
MAX_LABEL = 4
MAX_AGE = 150


@dataclass(frozen=True)
class SubjectFrames:
    """One subject's capture, loaded: ``images`` by frame name ``(ch, H, W)``, ``normals (3, H, W)``,
    ``mask (1, H, W)`` bool and ``regions (H, W)`` int64, each None when the dataset has none;
    ``exposure_factors``: frame name → the factor its pixels were scaled by to bring it to
    flash_cross's EXIF exposure (empty when the frames carry no exposure tags)."""

    subject: str
    images: dict[str, Tensor]
    normals: Tensor | None
    mask: Tensor | None
    regions: Tensor | None
    files: dict[str, Path]
    exposure_factors: dict[str, float] = field(default_factory=dict)

    @property
    def size(self) -> tuple[int, int]:
        return tuple(self.images["flash_cross"].shape[-2:])


def _read_array(path: Path) -> np.ndarray:
    """Pixels as stored (``(H, W)`` or ``(H, W, ch)``, RGB order) or a DatasetError naming the file."""
    try:
        return read_array(path)
    except UndecodableImageError as exc:
        raise DatasetError(f"not a readable image (corrupt or unsupported file; {exc.problem})", file=path) from None
    except FrameError as exc:
        raise DatasetError(exc.problem, file=path) from None


def _to_image(arr: np.ndarray, path: Path, subject: str, dtype, channels=None, encoding=None) -> Tensor:
    try:
        return decode_frame(arr, path, dtype, encoding, channels)
    except FrameError as exc:
        raise DatasetError(exc.problem, subject, path) from None


def _decode(name: str, arr: np.ndarray, path: Path, subject: str, dtype, encoding: str | None) -> Tensor:
    """A stored array → the tensor of its kind, checking what the format promises."""
    if name == "regions":
        if arr.ndim == 3:
            arr = arr[..., 0]
        if np.issubdtype(arr.dtype, np.floating) and not np.all(arr == np.round(arr)):
            raise DatasetError("region labels must be whole numbers", subject, path)
        labels = torch.as_tensor(arr.astype(np.int64))
        if int(labels.min()) < 0 or int(labels.max()) > MAX_LABEL:
            raise DatasetError(f"region labels must lie in 0…{MAX_LABEL}, found {int(labels.min())}…{int(labels.max())}",
                               subject, path)
        return labels
    if name == "mask":
        return torch.as_tensor((arr[..., 0] if arr.ndim == 3 else arr) != 0).unsqueeze(0)
    if name == "normals":
        if arr.ndim != 3 or arr.shape[2] < 3:
            raise DatasetError(f"a normal map needs 3 channels, got shape {arr.shape}", subject, path)
        if path.suffix == ".npy":
            n = torch.as_tensor(arr[..., :3].astype(np.float64)).permute(2, 0, 1)
        else:
            n = 2 * _to_image(arr[..., :3], path, subject, torch.float64, encoding="linear") - 1
        length = torch.linalg.vector_norm(n, dim=0, keepdim=True)
        n = torch.where((length - 1).abs() < 0.1, n / length.clamp_min(1e-12), torch.zeros_like(n))
        return n.to(dtype)
    return _to_image(arr, path, subject, dtype, (1, 3), encoding)


def _subject_files(folder: Path, subject: str) -> dict[str, Path]:
    files = find_frames(folder, FILE_NAMES, EXTENSIONS, subject)
    if "flash_cross" not in files:
        raise DatasetError(f"missing frame 'flash_cross' (one of {', '.join('flash_cross' + e for e in EXTENSIONS)})",
                           subject, folder)
    if "normals" not in files:
        missing = [g for g in GRADIENTS if g not in files]
        if missing:
            raise DatasetError(f"missing gradient frame(s) {', '.join(missing)} (needed when there is no normals map)",
                               subject, folder)
    return files


def _load_subject(subject: str, files: Mapping[str, Path], dtype, meta: Mapping | None = None) -> SubjectFrames:
    meta = meta or {}
    encodings = meta.get("encoding", {})
    factors = exposure_factors(subject, {n: p for n, p in files.items() if n not in MAPS},
                               meta.get("exposure", "normalize"))
    images, maps, size, ref = {}, {}, None, None
    for name, path in files.items():
        try:
            arr = _read_array(path)
        except DatasetError as exc:
            raise DatasetError(exc.problem, subject, path) from None
        t = _decode(name, arr, path, subject, dtype, encodings.get(name, encodings.get("default")))
        if size is None:
            size, ref = tuple(t.shape[-2:]), path.name
        elif tuple(t.shape[-2:]) != size:
            raise DatasetError(f"size {tuple(t.shape[-2:])} does not match {ref}'s {size}", subject, path)
        if name in factors:
            t = t * factors[name]
        (maps if name in MAPS else images)[name] = t
    return SubjectFrames(subject, images, maps.get("normals"), maps.get("mask"), maps.get("regions"), dict(files),
                         factors)


def _parse_rows(path: Path) -> list[dict[str, str]]:
    text = read_utf8(path)
    reader = csv.DictReader(io.StringIO(text))
    header = [h.strip() for h in (reader.fieldnames or [])]
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise DatasetError(f"missing column(s) {', '.join(missing)}; the header must hold {', '.join(REQUIRED_COLUMNS)}",
                           file=path)
    twice = sorted({h for h in header if header.count(h) > 1})
    if twice:
        raise DatasetError(f"column(s) {', '.join(twice)} appear more than once in the header", file=path)
    reader.fieldnames = header
    rows = []
    for row in reader:
        if not any((v or "").strip() for v in row.values() if isinstance(v, str)):
            continue
        if None in row:
            raise DatasetError(f"line {reader.line_num}: {len(header) + len(row[None])} cells, the header has "
                               f"{len(header)} columns", row.get("subject") or None, path)
        rows.append({k: (v or "").strip() for k, v in row.items()})
    if not rows:
        raise DatasetError("no subjects listed", file=path)
    return rows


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


@dataclass
class FaceDataset:
    """A validated capture dataset; frames are read on demand, one subject at a time.

    Attributes:
        root: the dataset folder.
        subjects: subject ids in ``subjects.csv`` order.
        ages: ``(S,)`` float64.
        covariates: column → list per subject (``gender``, ``skin_type``, ``cosmetics`` and any extra column).
        flash_direction: unit ``(3,)`` towards the flash (camera frame), from ``dataset.yaml``.
        meta: everything in ``dataset.yaml``.
        files: subject → frame name → path.
        skipped: ``(subject, reason)`` of subjects left out with ``on_error="skip"``.
    """

    root: Path
    subjects: tuple[str, ...]
    ages: Tensor
    covariates: dict[str, list]
    flash_direction: Tensor
    meta: dict
    files: dict[str, dict[str, Path]]
    skipped: list[tuple[str, str]] = field(default_factory=list)
    dtype: torch.dtype = torch.float32

    def __len__(self) -> int:
        return len(self.subjects)

    def __iter__(self) -> Iterator[SubjectFrames]:
        for s in self.subjects:
            yield self.load(s)

    def index(self, subject: str) -> int:
        try:
            return self.subjects.index(subject)
        except ValueError:
            raise KeyError(f"subject {subject!r} is not in {self.root}") from None

    def load(self, subject: str | int) -> SubjectFrames:
        """Read one subject's frames (fresh from disk every call)."""
        name = self.subjects[subject] if isinstance(subject, int) else self.subjects[self.index(subject)]
        return _load_subject(name, self.files[name], self.dtype, self.meta)

    __getitem__ = load

    def row(self, subject: str) -> dict:
        i = self.index(subject)
        return {"subject": subject, "age": float(self.ages[i]), **{k: v[i] for k, v in self.covariates.items()}}


def load_dataset(path, on_error: str = "raise", verify: bool = True, dtype=torch.float32) -> FaceDataset:
    """Open and validate a capture dataset.

    Checks ``subjects.csv`` (columns, ages that are numbers, M/F, skin type 1–6, yes/no,
    duplicate ids), that every row has a folder and every folder a row, that each subject has
    its required frames, and (``verify``) that every file decodes and all of a subject's files
    share one size. Frames are not kept: :meth:`FaceDataset.load` reads one subject at a time.

    Args:
        on_error: ``"raise"`` the first problem as :class:`DatasetError`, or ``"skip"`` the
            subjects with a problem, listing them in ``skipped`` (problems of the whole dataset —
            no ``subjects.csv``, missing columns, duplicate ids, bad ``dataset.yaml`` — always raise).
        verify: decode every file now (the default; off: only check that the files exist).

    Example:
        >>> import tempfile
        >>> root = tempfile.mkdtemp()
        >>> frames = {"s1": {"flash_cross": torch.rand(3, 8, 8), "normals": torch.tensor([0.0, 0.0, 1.0]).view(3, 1, 1).expand(3, 8, 8)}}
        >>> _ = write_dataset(root + "/d", [{"subject": "s1", "age": 31, "gender": "F", "skin_type": 3, "cosmetics": "no"}], frames)
        >>> ds = load_dataset(root + "/d"); ds.subjects, ds.ages.tolist(), ds.load("s1").normals.shape
        (('s1',), [31.0], torch.Size([3, 8, 8]))
    """
    if on_error not in ("raise", "skip"):
        raise ValueError(f"on_error: expected 'raise' or 'skip', got {on_error!r}")
    root = Path(path)
    if not root.is_dir():
        raise DatasetError("no such dataset folder", file=root)
    csv_path = root / "subjects.csv"
    require_regular(csv_path, "subjects.csv")
    if not csv_path.is_file():
        raise missing_subjects_csv(root)
    meta = _read_meta(root / "dataset.yaml")
    rows = _parse_rows(csv_path)
    seen: dict[str, int] = {}
    for line, row in enumerate(rows, 2):
        sid = row["subject"]
        if not sid:
            raise DatasetError(f"line {line}: empty subject id", file=csv_path)
        if sid in seen:
            raise DatasetError(f"duplicate subject id {sid!r} on lines {seen[sid]} and {line}", sid, csv_path)
        seen[sid] = line
    folders = subject_folders(root)
    skipped: list[tuple[str, str]] = []

    def problem(exc: DatasetError):
        if on_error == "raise":
            raise exc
        skipped.append((exc.subject, str(exc)))

    for name in sorted(set(folders) - {nfc(sid) for sid in seen}):
        problem(DatasetError("folder has no row in subjects.csv", folders[name].name, folders[name]))
    parsed, files = [], {}
    for line, row in enumerate(rows, 2):
        sid = row["subject"]
        try:
            entry = parse_row(row, line, csv_path)
            if nfc(sid) not in folders:
                raise DatasetError(f"line {line}: listed in subjects.csv but there is no folder {sid}/", sid, csv_path)
            found = _subject_files(folders[nfc(sid)], sid)
            if verify:
                _load_subject(sid, found, dtype, meta)
        except DatasetError as exc:
            problem(exc if exc.subject is not None else DatasetError(exc.problem, sid, exc.file))
            continue
        parsed.append(entry)
        files[sid] = found
    if not parsed:
        raise DatasetError("no usable subjects" + (f" ({len(skipped)} skipped: {skipped[0][1]} …)" if skipped else ""),
                           file=root)
    covariates = {k: [p[k] for p in parsed] for k in parsed[0] if k not in ("subject", "age")}
    flash = torch.tensor(meta.get("flash_direction", [0.0, 0.0, 1.0]), dtype=torch.float64)
    return FaceDataset(root, tuple(p["subject"] for p in parsed), torch.tensor([p["age"] for p in parsed], dtype=torch.float64),
                       covariates, flash / torch.linalg.vector_norm(flash), meta, files, skipped, dtype)


def _encode(name: str, t: Tensor, bits: int) -> np.ndarray:
    """A tensor → the array stored for it (PNG-ready, channels last, RGB)."""
    t = t.detach().cpu()
    if name == "regions":
        t = t.squeeze(0) if t.dim() == 3 else t
        if t.dim() != 2 or t.is_floating_point() and not bool((t == t.round()).all()):
            raise ValueError(f"regions: expected (H, W) integer labels, got {tuple(t.shape)} {t.dtype}")
        if int(t.min()) < 0 or int(t.max()) > MAX_LABEL:
            raise ValueError(f"regions: labels must lie in 0…{MAX_LABEL}")
        return t.numpy().astype(np.uint8)
    if name == "mask":
        t = t.squeeze(0) if t.dim() == 3 else t
        if t.dim() != 2:
            raise ValueError(f"mask: expected (H, W) or (1, H, W), got {tuple(t.shape)}")
        return (t != 0).numpy().astype(np.uint8) * 255
    if t.dim() != 3 or t.shape[0] not in ((3,) if name == "normals" else (1, 3)):
        raise ValueError(f"{name}: expected ({'3' if name == 'normals' else '1 or 3'}, H, W), got {tuple(t.shape)}")
    if not torch.isfinite(t).all():
        raise ValueError(f"{name}: expected finite values")
    v = (t.double() + 1) / 2 if name == "normals" else t.double()
    if name != "normals" and (float(v.min()) < 0 or float(v.max()) > 1):
        raise ValueError(f"{name}: a PNG frame holds [0, 1], got values in {float(v.min()):.4g}…{float(v.max()):.4g} "
                         "(scale the frame, or write bits='npy')")
    top = 255 if bits == 8 else 65535
    # 8-bit frames are stored sRGB-encoded, as the reader assumes for 8-bit files; normals are codes
    v = from_linear(v.clamp(0, 1).numpy(), "srgb" if bits == 8 and name != "normals" else "linear")
    arr = np.round(v * top).astype(np.uint8 if bits == 8 else np.uint16)
    return arr[0] if arr.shape[0] == 1 else arr.transpose(1, 2, 0)


def _csv_text(rows: Sequence[Mapping]) -> str:
    columns = list(REQUIRED_COLUMNS)
    for r in rows:
        columns += [k for k in r if k not in columns]
    buf = io.StringIO()
    w = csv.DictWriter(buf, columns, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in columns})
    return buf.getvalue()


class DatasetWriter:
    """Write a dataset subject by subject into a hidden folder beside ``path``; on a clean exit
    it replaces ``path`` in one rename (an interrupted write leaves no half dataset behind).

    ``bits`` 8 or 16 stores PNGs (regions and mask always 8 bit); ``"npy"`` stores float arrays
    (normals as the vectors themselves).
    """

    def __init__(self, path, flash_direction=None, notes: str | None = None, bits: int | str = 16,
                 overwrite: bool = False, extra: Mapping | None = None):
        if bits not in (8, 16, "npy"):
            raise ValueError(f"bits: expected 8, 16 or 'npy', got {bits!r}")
        self.path, self.bits, self.overwrite = Path(path), bits, overwrite
        if self.path.exists() and not overwrite and (not self.path.is_dir() or any(self.path.iterdir())):
            raise FileExistsError(f"{self.path}: exists and is not empty (pass overwrite=True to replace it)")
        self.meta = {"flash_direction": [float(v) for v in (flash_direction if flash_direction is not None else (0, 0, 1))],
                     "bit_depth": bits, **({"notes": notes} if notes else {}), **dict(extra or {})}
        self.rows: list[dict] = []
        self._tmp: Path | None = None

    def __enter__(self) -> "DatasetWriter":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._remove_leftovers()
        # the writer's pid in the name tells a later writer whether the folder is a killed one's
        self._tmp = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.{os.getpid()}-", dir=self.path.parent))
        umask = os.umask(0)
        os.umask(umask)
        self._tmp.chmod(0o777 & ~umask)  # mkdtemp makes 0700; the dataset gets the umask's mode as any new folder
        return self

    def _remove_leftovers(self) -> None:
        """Remove the temporary folders of writers of ``path`` that were killed (SIGKILL) mid-write."""
        if os.name != "posix":
            return
        for old in self.path.parent.glob(f".{glob.escape(self.path.name)}.*-*"):
            pid = old.name[len(self.path.name) + 2:].split("-", 1)[0]
            if old.is_dir() and pid.isdigit() and not _running(int(pid)):
                shutil.rmtree(old, ignore_errors=True)

    def add(self, row: Mapping, frames: Mapping[str, Tensor]) -> None:
        """One subject: its ``subjects.csv`` row and its frames (see the module docstring for names)."""
        if self._tmp is None:
            raise RuntimeError("DatasetWriter: use it as a context manager")
        missing = [c for c in REQUIRED_COLUMNS if c not in row]
        if missing:
            raise ValueError(f"row: missing {', '.join(missing)}")
        sid = str(row["subject"])
        if not sid or "/" in sid or sid.startswith("."):
            raise ValueError(f"subject: {sid!r} is not a usable folder name")
        try:
            sid.encode("utf-8")
        except UnicodeEncodeError:
            raise ValueError(f"subject: {sid!r} is not valid text (subjects.csv is UTF-8)") from None
        if any(r["subject"] == sid for r in self.rows):
            raise ValueError(f"subject: duplicate id {sid!r}")
        # what load_dataset would refuse is refused here
        parse_row({k: str(v).strip() for k, v in row.items()}, len(self.rows) + 2, self.path / "subjects.csv")
        sizes = {name: tuple(t.shape[-2:]) for name, t in frames.items()}
        if len(set(sizes.values())) > 1:
            raise ValueError(f"frames of {sid!r}: all share one size, got {sizes}")
        unknown = [k for k in frames if k not in FILE_NAMES]
        if unknown:
            raise ValueError(f"frames of {sid!r}: unknown name(s) {', '.join(unknown)}; expected {', '.join(FILE_NAMES)}")
        folder = self._tmp / sid
        folder.mkdir()
        for name, t in frames.items():
            if self.bits == "npy" and name not in ("regions", "mask"):
                t = t.detach().cpu()
                if t.dim() != 3 or not torch.isfinite(t).all():
                    raise ValueError(f"{name}: expected finite (ch, H, W), got {tuple(t.shape)}")
                write_npy(folder / f"{name}.npy", t.double().numpy().transpose(1, 2, 0).squeeze(-1)
                          if t.shape[0] == 1 else t.double().numpy().transpose(1, 2, 0))
            else:
                write_array(folder / f"{name}.png", _encode(name, t, 16 if self.bits == "npy" else self.bits))
        self.rows.append({**{k: v for k, v in row.items()}, "subject": sid})

    def add_file(self, name: str, text: str) -> None:
        """An extra text file at the dataset root (e.g. ``truth.csv``)."""
        (self._tmp / name).write_text(text, encoding="utf-8")

    def __exit__(self, exc_type, exc, tb):
        tmp, self._tmp = self._tmp, None
        if exc_type is not None:
            shutil.rmtree(tmp, ignore_errors=True)
            return False
        try:
            import yaml

            (tmp / "subjects.csv").write_text(_csv_text(self.rows), encoding="utf-8")
            (tmp / "dataset.yaml").write_text(yaml.safe_dump(self.meta, sort_keys=False), encoding="utf-8")
            if self.path.exists():
                old = self.path.with_name(f".{self.path.name}.old")
                _remove(old)
                os.replace(self.path, old)
                os.replace(tmp, self.path)
                _remove(old)
            else:
                os.replace(tmp, self.path)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return False


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove(path: Path) -> None:
    """Remove a retired dataset: a folder, or the symlink that pointed at one."""
    if path.is_symlink():
        path.unlink()
    else:
        shutil.rmtree(path, ignore_errors=True)


def write_dataset(path, subjects: Sequence[Mapping], frames: Mapping[str, Mapping[str, Tensor]], *,
                  flash_direction=None, notes: str | None = None, bits: int | str = 16, overwrite: bool = False,
                  files: Mapping[str, str] | None = None) -> Path:
    """Write a dataset in the format above, atomically (the whole folder appears at once).

    Args:
        subjects: one row per subject (``subject, age, gender, skin_type, cosmetics`` and any extra columns).
        frames: subject → frame name → tensor: images ``(ch, H, W)`` in [0, 1] for PNG, ``normals
            (3, H, W)`` unit vectors, ``mask (1, H, W)``, ``regions (H, W)`` labels 0–4.
        flash_direction: ``[x, y, z]`` towards the flash, written to ``dataset.yaml``.
        bits: 8 or 16 (PNG) or ``"npy"`` (float arrays; mask and regions stay PNG).
        files: extra text files at the root, name → content.
    """
    with DatasetWriter(path, flash_direction, notes, bits, overwrite) as w:
        for row in subjects:
            sid = str(row.get("subject", ""))
            if sid not in frames:
                raise ValueError(f"frames: no frames for subject {sid!r}")
            w.add(row, frames[sid])
        for name, text in (files or {}).items():
            w.add_file(name, text)
    return Path(path)
