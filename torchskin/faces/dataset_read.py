"""Reading a capture dataset (:mod:`~torchskin.faces.dataset_format`): validated on opening,
frames read one subject at a time."""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Mapping

import numpy as np
import torch
from torch import Tensor

from ..capture.stage import GRADIENTS
from ..data.images import FrameError, UndecodableImageError, decode_frame, read_array
from ..errors import DatasetError
from .dataset_exposure import exposure_factors
from .dataset_files import find_frames, missing_subjects_csv, nfc, require_regular, subject_folders
from .dataset_format import EXTENSIONS, FILE_NAMES, MAPS, MAX_LABEL, REQUIRED_COLUMNS, _read_meta, parse_row, read_utf8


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


def _subject_lines(rows: list[dict[str, str]], csv_path: Path) -> dict[str, int]:
    """Subject id → its line in ``subjects.csv``; an empty or repeated id is a :class:`DatasetError`."""
    seen: dict[str, int] = {}
    for line, row in enumerate(rows, 2):
        sid = row["subject"]
        if not sid:
            raise DatasetError(f"line {line}: empty subject id", file=csv_path)
        if sid in seen:
            raise DatasetError(f"duplicate subject id {sid!r} on lines {seen[sid]} and {line}", sid, csv_path)
        seen[sid] = line
    return seen


def load_dataset(path, on_error: str = "raise", *, verify: bool = True, dtype=torch.float32) -> FaceDataset:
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
        >>> from torchskin.faces import write_dataset
        >>> root = tempfile.mkdtemp()
        >>> frames = {"s1": {"flash_cross": torch.rand(3, 8, 8), "normals": torch.tensor([0.0, 0.0, 1.0]).view(3, 1, 1).expand(3, 8, 8)}}
        >>> _ = write_dataset(root + "/d", [{"subject": "s1", "age": 31, "gender": "F", "skin_type": 3, "cosmetics": "no"}], frames)
        >>> ds = load_dataset(root + "/d"); ds.subjects, ds.ages.tolist(), ds.load("s1").normals.shape
        (('s1',), [31.0], torch.Size([3, 8, 8]))
    """
    if on_error not in ("raise", "skip"):
        raise ValueError(f"on_error: expected 'raise' or 'skip', got {on_error!r}")
    root = Path(path)
    csv_path = _subjects_csv(root)
    meta = _read_meta(root / "dataset.yaml")
    rows = _parse_rows(csv_path)
    seen = _subject_lines(rows, csv_path)
    folders = subject_folders(root)
    skipped: list[tuple[str, str]] = []

    def problem(exc: DatasetError):
        if on_error == "raise":
            raise exc
        skipped.append((exc.subject, str(exc)))

    for name in sorted(set(folders) - {nfc(sid) for sid in seen}):
        problem(DatasetError("folder has no row in subjects.csv", folders[name].name, folders[name]))
    decode = (lambda sid, found: _load_subject(sid, found, dtype, meta)) if verify else None
    parsed, files = _usable_subjects(rows, csv_path, folders, problem, decode)
    if not parsed:
        raise DatasetError("no usable subjects" + (f" ({len(skipped)} skipped: {skipped[0][1]} …)" if skipped else ""),
                           file=root)
    covariates = {k: [p[k] for p in parsed] for k in parsed[0] if k not in ("subject", "age")}
    flash = torch.tensor(meta.get("flash_direction", [0.0, 0.0, 1.0]), dtype=torch.float64)
    return FaceDataset(root, tuple(p["subject"] for p in parsed), torch.tensor([p["age"] for p in parsed], dtype=torch.float64),
                       covariates, flash / torch.linalg.vector_norm(flash), meta, files, skipped, dtype)


def _subjects_csv(root: Path) -> Path:
    """The dataset's ``subjects.csv``; no dataset folder, or none in it, is a :class:`DatasetError`."""
    if not root.is_dir():
        raise DatasetError("no such dataset folder", file=root)
    csv_path = root / "subjects.csv"
    require_regular(csv_path, "subjects.csv")
    if not csv_path.is_file():
        raise missing_subjects_csv(root)
    return csv_path


def _usable_subjects(rows: list[dict], csv_path: Path, folders: dict, problem, decode
                     ) -> tuple[list[dict], dict[str, dict[str, Path]]]:
    """The parsed rows of the subjects whose row, folder and files are good, and their files; each
    problem is given to ``problem`` (which raises it or records the subject as skipped). ``decode``:
    None, or reads a subject's files now (``decode(subject, files)``)."""
    parsed, files = [], {}
    for line, row in enumerate(rows, 2):
        sid = row["subject"]
        try:
            entry = parse_row(row, line, csv_path)
            if nfc(sid) not in folders:
                raise DatasetError(f"line {line}: listed in subjects.csv but there is no folder {sid}/", sid, csv_path)
            found = _subject_files(folders[nfc(sid)], sid)
            if decode is not None:
                decode(sid, found)
        except DatasetError as exc:
            problem(exc if exc.subject is not None else DatasetError(exc.problem, sid, exc.file))
            continue
        parsed.append(entry)
        files[sid] = found
    return parsed, files
