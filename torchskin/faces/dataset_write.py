"""Writing a capture dataset (:mod:`~torchskin.faces.dataset_format`) atomically, subject by subject."""
from __future__ import annotations

import glob
import os
import shutil
import tempfile
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import torch
from torch import Tensor

from ..data.images import from_linear, write_array, write_npy
from ..io import csv_text
from .dataset_format import FILE_NAMES, MAX_LABEL, REQUIRED_COLUMNS, parse_row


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


class DatasetWriter:
    """Write a dataset subject by subject into a hidden folder beside ``path``; on a clean exit
    it replaces ``path`` in one rename (an interrupted write leaves no half dataset behind).

    ``bits`` 8 or 16 stores PNGs (regions and mask always 8 bit); ``"npy"`` stores float arrays
    (normals as the vectors themselves).
    """

    def __init__(self, path, flash_direction=None, notes: str | None = None, bits: int | str = 16, *,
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

            (tmp / "subjects.csv").write_text(csv_text(self.rows, REQUIRED_COLUMNS), encoding="utf-8")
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
    with DatasetWriter(path, flash_direction, notes, bits, overwrite=overwrite) as w:
        for row in subjects:
            sid = str(row.get("subject", ""))
            if sid not in frames:
                raise ValueError(f"frames: no frames for subject {sid!r}")
            w.add(row, frames[sid])
        for name, text in (files or {}).items():
            w.add_file(name, text)
    return Path(path)
