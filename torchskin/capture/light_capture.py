"""Multi-light captures on disk: one frame per distant light, read and written with validation.

::

    CAPTURE/
      lights.csv     frame,x,y,z[,intensity]: the frame's file (or its name without suffix), the unit
                     direction towards its light in the camera frame (x right, y up, z towards the
                     camera; lengths are normalized) and the light's relative intensity (default 1)
      <frames>       the frames lights.csv names (PNG, TIFF, JPEG, RAW or .npy), one size, gray or RGB
      dataset.yaml   optional: encoding srgb | linear | gamma:<g>, or a mapping frame → encoding
                     with an optional ``default``; notes
      mask.png       optional: non-zero marks the pixels to fit
      normals.png    optional: rgb = (n + 1)/2, camera frame (or normals.npy, (H, W, 3) vectors)

The camera is orthographic, looking along −z. Frames are decoded to linear light by the one frame
reader (:mod:`torchskin.data.images`); a frame's radiance is its light divided by its light's
intensity (:meth:`LightCapture.radiance`), its saturation judged on the stored values. Yale Face Database B
folders (``*A±aaaE±ee.pgm``) and the photometric-stereo sphere sets (``psm/gray``, ``psm/chrome``,
whose ``lights.txt`` lies in the parent folder) are read as such captures directly, with a
``mask.png`` beside their frames when there is one.
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from ..data.images import FrameError, check_encoding, decode_frame, read_array
from ..data.normal_maps import load_normal_map
from ..data.photometric import load_psm, load_yale
from ..errors import FileFormatError, InputError
from .files import SUFFIXES, find_frame

COLUMNS = ("frame", "x", "y", "z")
META_KEYS = ("encoding", "notes")


@dataclass(frozen=True)
class LightCapture:
    """Frames ``(N, ch, H, W)`` of linear light as stored (white = 1) under distant lights ``lights
    (N, 3)`` (unit, towards the light, camera frame); ``mask (H, W)`` bool (all True without a mask
    file), ``normals (3, H, W)`` or None (zero where a stored normal is unusable), ``names`` of the
    frames, the ``folder`` they came from (None for one made in memory) and the lights' relative
    ``intensity (N,)`` (None: all 1)."""

    frames: Tensor
    lights: Tensor
    mask: Tensor
    normals: Tensor | None
    names: tuple[str, ...]
    folder: Path | None
    intensity: Tensor | None = None

    def radiance(self, frames: Tensor | None = None, index=slice(None)) -> Tensor:
        """``frames`` (default the capture's; ``(N, ch, ...)``, lights ``index`` of them) divided by
        their lights' intensities."""
        frames = self.frames[index] if frames is None else frames
        if self.intensity is None:
            return frames
        gain = self.intensity[index].to(frames)
        return frames / gain.view(-1, *([1] * (frames.dim() - 1)))

    @property
    def size(self) -> tuple[int, int]:
        return tuple(self.frames.shape[-2:])


def _number(text: str, column: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise FileFormatError(f"{where}: {column} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise FileFormatError(f"{where}: {column} {text!r}: expected a finite number")
    return value


def _light_row(row: list[str], header: list[str], where: str) -> tuple[str, list[float], float]:
    if len(row) != len(header):
        raise FileFormatError(f"{where}: {len(row)} cells, the header has {len(header)} columns ({','.join(header)})")
    cells = dict(zip(header, (c.strip() for c in row)))
    if not cells["frame"]:
        raise FileFormatError(f"{where}: empty frame name")
    direction = [_number(cells[c], c, where) for c in "xyz"]
    if math.hypot(*direction) < 1e-9:
        raise FileFormatError(f"{where}: light direction ({', '.join(cells[c] for c in 'xyz')}) has zero length; "
                              "expected the direction towards the light")
    intensity = _number(cells["intensity"], "intensity", where) if cells.get("intensity") else 1.0
    if intensity <= 0:
        raise FileFormatError(f"{where}: intensity {cells['intensity']!r}: expected a positive number")
    return cells["frame"], direction, intensity


def read_lights(path: Path) -> tuple[list[tuple[str, int]], Tensor, Tensor]:
    """``lights.csv`` → ``(frame name, line)`` per light, unit directions ``(N, 3)`` float64 and
    intensities ``(N,)``.

    Raises:
        FileFormatError: a missing column, a row of the wrong length, a cell that is not a finite
            number, a zero-length direction, an intensity ≤ 0, a frame listed twice, no rows; the
            message names the file and line.
    """
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FileFormatError(f"{path}: not UTF-8 text (byte offset {exc.start})") from None
    rows = [(n, r) for n, r in enumerate(csv.reader(io.StringIO(text)), 1) if any(c.strip() for c in r)]
    if not rows:
        raise FileFormatError(f"{path}: empty; expected the header {','.join(COLUMNS)}[,intensity] and one row per light")
    header = [h.strip() for h in rows[0][1]]
    if header[:4] != list(COLUMNS) or header[4:] not in ([], ["intensity"]):
        raise FileFormatError(f"{path}:{rows[0][0]}: header {','.join(header)!r}: expected "
                              f"{','.join(COLUMNS)} or {','.join(COLUMNS)},intensity")
    names, dirs, gains, seen = [], [], [], {}
    for line, row in rows[1:]:
        name, direction, intensity = _light_row(row, header, f"{path}:{line}")
        if name in seen:
            raise FileFormatError(f"{path}:{line}: frame {name!r} is listed twice (lines {seen[name]} and {line})")
        seen[name] = line
        names.append((name, line))
        dirs.append(direction)
        gains.append(intensity)
    if not names:
        raise FileFormatError(f"{path}: no lights listed below the header")
    d = torch.tensor(dirs, dtype=torch.float64)
    return names, d / torch.linalg.vector_norm(d, dim=1, keepdim=True), torch.tensor(gains, dtype=torch.float64)


def _read_meta(path: Path) -> dict:
    if not path.is_file():
        return {}
    import yaml

    try:
        meta = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{path}: not valid UTF-8 YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(meta, dict) or set(meta) - set(META_KEYS):
        raise FileFormatError(f"{path}: expected a mapping with some of the keys {', '.join(META_KEYS)}, got "
                              f"{sorted(meta) if isinstance(meta, dict) else type(meta).__name__}")
    spec = meta.get("encoding", {})
    spec = spec if isinstance(spec, dict) else {"default": spec}
    try:
        meta["encoding"] = {str(k): check_encoding(v, f"{path}: encoding of {k}") for k, v in spec.items()}
    except ValueError as exc:
        raise FileFormatError(str(exc)) from None
    return meta


def _frame_file(folder: Path, name: str, where: str) -> Path:
    direct = folder / name
    if Path(name).suffix.lower() in SUFFIXES and direct.is_file():
        return direct
    found = find_frame(folder, name)
    if found is None:
        raise InputError(f"{where}: frame {name!r}: no such file in {folder} (as {name} or {name}"
                         f"{'/'.join(SUFFIXES)})")
    return found


def _read_frames(folder: Path, names: list[tuple[str, int]], encodings: dict, dtype) -> Tensor:
    frames, first = [], None
    for name, line in names:
        path = _frame_file(folder, name, f"{folder / 'lights.csv'}:{line}")
        encoding = encodings.get(name, encodings.get(Path(name).stem, encodings.get("default")))
        try:
            t = decode_frame(read_array(path), path, dtype, encoding, channels=(1, 3))
        except FrameError as exc:
            raise FileFormatError(str(exc)) from None
        if first is None:
            first = (path, t.shape)
        elif t.shape != first[1]:
            raise InputError(f"{path}: frame of {t.shape[0]} channel(s) × {tuple(t.shape[1:])} pixels; expected the "
                             f"{first[1][0]} × {tuple(first[1][1:])} of {first[0].name} (every frame one size)")
        frames.append(t)
    return torch.stack(frames)


def _read_mask(folder: Path, size: tuple[int, int]) -> Tensor:
    path = folder / "mask.png"
    if not path.is_file():
        return torch.ones(size, dtype=torch.bool)
    arr = read_array(path)
    mask = torch.as_tensor((arr[..., 0] if arr.ndim == 3 else arr) != 0)
    if tuple(mask.shape) != size:
        raise InputError(f"{path}: mask of {tuple(mask.shape)} pixels; expected the frames' {size}")
    return mask


def _read_normals(folder: Path, size: tuple[int, int], dtype) -> Tensor | None:
    png, npy = folder / "normals.png", folder / "normals.npy"
    if png.is_file() and npy.is_file():
        raise InputError(f"{folder}: normals are stored twice (normals.png and normals.npy); keep one")
    if png.is_file():
        n, valid = load_normal_map(png, dtype=dtype)
        path = png
    elif npy.is_file():
        arr = read_array(npy)
        if arr.ndim != 3 or arr.shape[2] != 3 or not np.all(np.isfinite(arr)):
            raise FileFormatError(f"{npy}: expected finite normals (H, W, 3), got {arr.dtype} {arr.shape}")
        n = torch.as_tensor(arr.astype(np.float64)).permute(2, 0, 1)
        length = torch.linalg.vector_norm(n, dim=0, keepdim=True)
        n = torch.where(length > 1e-6, n / length.clamp_min(1e-12), torch.zeros_like(n)).to(dtype)
        path = npy
    else:
        return None
    if tuple(n.shape[-2:]) != size:
        raise InputError(f"{path}: normals of {tuple(n.shape[-2:])} pixels; expected the frames' {size}")
    return n


def _psm_set(folder: Path) -> bool:
    return (folder.parent / "lights.txt").is_file() and (folder / f"{folder.name}.0.tga").is_file()


def load_light_capture(folder, dtype: torch.dtype = torch.float32) -> LightCapture:
    """Read a multi-light capture folder (the format above), a Yale B folder or a psm sphere set.

    Raises:
        FileNotFoundError: no such folder.
        FileFormatError: a bad ``lights.csv`` (the file and line), ``dataset.yaml``, frame or normal map.
        InputError: a frame ``lights.csv`` names that is missing, frames of different sizes, a mask
            or normal map of another size; a folder of none of the three kinds.

    Example:
        >>> import tempfile
        >>> lights = torch.tensor([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.6, 0.8]])
        >>> folder = write_light_capture(tempfile.mkdtemp() + "/cap", torch.rand(3, 1, 4, 5), lights)
        >>> cap = load_light_capture(folder); cap.frames.shape, cap.lights[1].tolist(), cap.normals
        (torch.Size([3, 1, 4, 5]), [0.6000000238418579, 0.0, 0.800000011920929], None)
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"capture: {folder} is not a folder")
    if not (folder / "lights.csv").is_file():
        return _known_set(folder, dtype)
    names, lights, gains = read_lights(folder / "lights.csv")
    meta = _read_meta(folder / "dataset.yaml")
    frames = _read_frames(folder, names, meta.get("encoding", {}), dtype)
    size = tuple(frames.shape[-2:])
    return LightCapture(frames, lights.to(dtype), _read_mask(folder, size), _read_normals(folder, size, dtype),
                        tuple(n for n, _ in names), folder, gains.to(dtype))


def _known_set(folder: Path, dtype) -> LightCapture:
    if _psm_set(folder):
        s = load_psm(folder.parent, folder.name, dtype)
    elif any(p.suffix.lower() == ".pgm" for p in folder.iterdir()):
        s = load_yale(folder, dtype)
    else:
        raise InputError(f"capture: {folder} has no lights.csv (frame,x,y,z[,intensity]) and is neither a Yale B "
                         "folder (*A±aaaE±ee.pgm) nor a psm sphere set (psm/<name>/<name>.<i>.tga)")
    mask = s.mask[0].bool() & _read_mask(folder, tuple(s.images.shape[-2:]))
    return LightCapture(s.images, s.lights, mask, None, s.names, folder)


def write_light_capture(folder, frames: Tensor, lights: Tensor, mask: Tensor | None = None,
                        normals: Tensor | None = None) -> Path:
    """Write frames ``(N, ch, H, W)`` (linear floats, as ``.npy``), ``lights (N, 3)``, an optional
    ``mask (H, W)`` and ``normals (3, H, W)`` (as ``normals.npy``) in the format above, into a new
    folder, atomically; returns it."""
    from ..io import staged_output, write_text
    from ..data.images import write_array, write_npy

    if frames.dim() != 4 or lights.shape != (frames.shape[0], 3):
        raise ValueError(f"frames, lights: expected (N, ch, H, W) and (N, 3), got {tuple(frames.shape)} and "
                         f"{tuple(lights.shape)}")
    rows = ["frame,x,y,z"]
    with staged_output(folder, owned=("lights.csv",)) as tmp:
        for i, frame in enumerate(frames):
            write_npy(tmp / f"light_{i:03d}.npy", frame.detach().permute(1, 2, 0).cpu().double().numpy())
            rows.append(f"light_{i:03d}," + ",".join(repr(float(v)) for v in lights[i]))
        write_text(tmp / "lights.csv", "\n".join(rows) + "\n")
        if mask is not None:
            write_array(tmp / "mask.png", mask.detach().cpu().numpy().astype(np.uint8) * 255)
        if normals is not None:
            write_npy(tmp / "normals.npy", normals.detach().permute(1, 2, 0).cpu().double().numpy())
    return Path(folder)
