"""The one frame reader and writer: image files and ``.npy`` arrays to float tensors and back, with
errors that name the file.

Every image read and write of the package goes through here. Bytes are read and written by NumPy
(:func:`numpy.fromfile`, :meth:`numpy.ndarray.tofile`) and only decoded/encoded by OpenCV
(``cv2.imdecode``/``cv2.imencode``): OpenCV's own file functions crash on paths that are not valid
UTF-8. Writes are atomic (:func:`torchskin.io.atomic_path`).

A frame declaring more than :data:`MAX_FRAME_PIXELS` pixels is refused from its header, before
anything is decoded (a small compressed file can declare an image of gigabytes).

Stored layouts: images as their codec stores them (gray, RGB or RGBA, 8/16 bit or float), ``.npy``
as ``(H, W)`` or ``(H, W, ch)`` float arrays, channels last, RGB; RAW camera files
(:data:`RAW_SUFFIXES`) through rawpy (the optional extra ``torchskin[raw]``).

Encodings (how stored values map to linear light, :data:`ENCODINGS`): ``"srgb"`` (the exact
IEC 61966-2-1 curve), ``"linear"`` (values as stored) or ``"gamma:<g>"`` (v ** g). Integers are
first scaled by their range to [0, 1]. The default is ``"srgb"`` for 8-bit files and ``"linear"``
for 16-bit, float and RAW ones (:func:`default_encoding`). Frames are decoded to linear floats
before any arithmetic.
"""
from __future__ import annotations

import io
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from ..errors import FileFormatError, InputError
from ._text import require_file

ENCODINGS = ("srgb", "linear", "gamma:<g>")
RAW_SUFFIXES = (".dng", ".arw", ".cr2", ".nef")
# the largest frame read: above any camera sensor a capture uses (a 16-bit RGB frame of this size
# is 0.9 GB as stored and 1.8 GB as float32 channels)
MAX_FRAME_PIXELS = 150_000_000


class FrameError(FileFormatError):
    """A frame file that cannot be used: ``path`` and ``problem`` (what is wrong with it)."""

    def __init__(self, problem: str, path: os.PathLike):
        self.problem, self.path = problem, Path(path)
        super().__init__(f"{self.path}: {problem}")


class UndecodableImageError(FrameError):
    """An image file its codec cannot decode (corrupt, truncated or of an unsupported kind)."""


def check_encoding(encoding, name: str = "encoding") -> str:
    """``encoding`` if it is one of :data:`ENCODINGS` (``gamma:<g>`` with a finite g > 0), else a
    ValueError naming ``name``.

    Example:
        >>> check_encoding("gamma:2.2"), check_encoding("srgb")
        ('gamma:2.2', 'srgb')
    """
    if encoding in ("srgb", "linear"):
        return encoding
    if isinstance(encoding, str) and encoding.startswith("gamma:"):
        try:
            g = float(encoding[6:])
        except ValueError:
            g = float("nan")
        if np.isfinite(g) and g > 0:
            return encoding
    raise InputError(f"{name}: expected one of {', '.join(ENCODINGS)} (g a positive number), got {encoding!r}")


def default_encoding(arr: np.ndarray) -> str:
    """The encoding a file of this dtype is read with when none is stated: ``"srgb"`` for 8-bit
    integers (how cameras and image editors write them), ``"linear"`` for the rest."""
    return "srgb" if arr.dtype == np.uint8 else "linear"


def to_linear(v: np.ndarray, encoding: str) -> np.ndarray:
    """Encoded values (integers already scaled to [0, 1]) → linear light, float64.

    Example:
        >>> round(float(to_linear(np.array(128 / 255), "srgb")), 5)
        0.21586
    """
    v = np.asarray(v, dtype=np.float64)
    if encoding == "linear":
        return v
    a = np.abs(v)
    if encoding == "srgb":
        out = np.where(a <= 0.04045, a / 12.92, ((a + 0.055) / 1.055) ** 2.4)
    else:
        out = a ** float(check_encoding(encoding)[6:])
    return np.sign(v) * out


def from_linear(v: np.ndarray, encoding: str) -> np.ndarray:
    """Linear light → encoded values (the inverse of :func:`to_linear`), float64."""
    v = np.asarray(v, dtype=np.float64)
    if encoding == "linear":
        return v
    a = np.abs(v)
    if encoding == "srgb":
        out = np.where(a <= 0.0031308, 12.92 * a, 1.055 * a ** (1 / 2.4) - 0.055)
    else:
        out = a ** (1 / float(check_encoding(encoding)[6:]))
    return np.sign(v) * out


def _read_tga(path: Path) -> np.ndarray:
    # OpenCV has no TGA codec; the uncompressed true-color/gray variants (types 2
    # and 3, as the photometric-stereo course data uses) are a plain header + pixels.
    raw = path.read_bytes()
    if len(raw) < 18:
        raise FrameError("too short for a TGA header", path)
    id_len, cmap_type, img_type = raw[0], raw[1], raw[2]
    width, height = int.from_bytes(raw[12:14], "little"), int.from_bytes(raw[14:16], "little")
    depth, desc = raw[16], raw[17]
    if cmap_type != 0 or img_type not in (2, 3) or depth not in (8, 24, 32):
        raise FrameError(f"only uncompressed 8/24/32-bit TGA is supported "
                         f"(image type {img_type}, color map {cmap_type}, {depth} bits)", path)
    ch = depth // 8
    start = 18 + id_len
    need = width * height * ch
    if len(raw) < start + need:
        raise FrameError(f"truncated TGA: the file ends at byte offset {len(raw)}, its pixels need "
                         f"bytes {start}–{start + need - 1}", path)
    img = np.frombuffer(raw, dtype=np.uint8, count=need, offset=start).reshape(height, width, ch)
    if not desc & 0x20:                       # origin at the bottom-left: flip to top-down
        img = img[::-1]
    if ch >= 3:
        img = img[..., [2, 1, 0] + ([3] if ch == 4 else [])]   # BGR(A) → RGB(A)
    return np.ascontiguousarray(img)


def _read_raw(path: Path) -> np.ndarray:
    """A RAW camera file → linear 16-bit RGB through LibRaw: black level subtracted, no
    auto-brightness, gamma 1, the camera's as-shot white balance, sRGB primaries. Tested on a
    synthetic Bayer mosaic only, not on a real camera's file."""
    try:
        import rawpy
    except ImportError:
        raise FrameError("a RAW camera file needs rawpy: pip install 'torchskin[raw]'", path) from None
    try:
        # a file object, not the path: LibRaw's own open fails on paths that are not valid UTF-8
        with rawpy.imread(io.BytesIO(path.read_bytes())) as raw:
            rgb = raw.postprocess(gamma=(1, 1), no_auto_bright=True, output_bps=16, use_camera_wb=True,
                                  user_flip=0)
    except Exception as exc:        # rawpy raises its own LibRaw error classes
        raise UndecodableImageError(f"not a decodable RAW file ({type(exc).__name__}: {exc})", path) from None
    return np.ascontiguousarray(rgb, dtype=np.uint16)


def _read_npy(path: Path) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise FrameError(f"not a readable .npy array ({exc})", path) from None
    if arr.ndim not in (2, 3) or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise FrameError(f"expected a numeric (H, W) or (H, W, ch) array, got {arr.dtype} {arr.shape}", path)
    return arr


def read_array(path) -> np.ndarray:
    """A frame's pixels as stored: ``(H, W)`` or ``(H, W, ch)`` in RGB(A) order, the stored dtype.

    PNG/PGM/TIFF/JPEG/… through ``cv2.imdecode`` (8 or 16 bit kept exact), uncompressed TGA
    directly, ``.npy`` by NumPy, RAW camera files (:data:`RAW_SUFFIXES`) by rawpy as linear 16 bit.

    Raises:
        FileNotFoundError: no such file.
        UndecodableImageError: an image its codec cannot decode (a :class:`FrameError`).
        FrameError: an unsupported TGA, or an ``.npy`` of another shape or kind.
    """
    path = require_file(path, "image")
    suffix = path.suffix.lower()
    if suffix == ".tga":
        return _read_tga(path)
    if suffix == ".npy":
        return _read_npy(path)
    if suffix in RAW_SUFFIXES:
        return _read_raw(path)
    import cv2

    raw = np.fromfile(path, dtype=np.uint8)
    check_frame_size(raw, path)
    img = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED) if raw.size else None
    if img is None:
        raise UndecodableImageError(f"not a decodable image ({raw.size} bytes, starting {raw[:8].tobytes()!r})", path)
    if img.ndim == 3:
        img = img[..., ::-1] if img.shape[2] == 3 else img[..., [2, 1, 0, 3]]
    return np.ascontiguousarray(img)


_HEADER_BYTES = 1 << 16          # where a PNG's or JPEG's size stands (a JPEG's after its EXIF block)


def _png_size(head: bytes) -> tuple[int, int] | None:
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    return None


def _jpeg_size(head: bytes) -> tuple[int, int] | None:
    """(W, H) from a JPEG's start-of-frame marker, None when the header holds none."""
    if head[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 <= len(head) and head[i] == 0xFF:
        marker = head[i + 1]
        if marker == 0xFF:                              # fill byte
            i += 1
        elif 0xD0 <= marker <= 0xD7 or marker == 0x01:  # markers without a length
            i += 2
        elif 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            return int.from_bytes(head[i + 7:i + 9], "big"), int.from_bytes(head[i + 5:i + 7], "big")
        elif marker == 0xDA:                            # the scan starts: no frame header before it
            return None
        else:
            i += 2 + int.from_bytes(head[i + 2:i + 4], "big")
    return None


def _codec_size(data, path) -> tuple[int, int] | None:
    """(W, H) from the header of another format (TIFF, …) as Pillow reads it, without decoding."""
    try:
        from PIL import Image, UnidentifiedImageError
    except ImportError:
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as img:
                return img.size
    except Image.DecompressionBombError as exc:
        raise FrameError(f"{exc}; not decoded", path) from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
        return None


def check_frame_size(data, path) -> None:
    """Refuse an image file whose header declares more than :data:`MAX_FRAME_PIXELS` pixels, with a
    :class:`FrameError` naming the size, before anything is decoded.

    Args:
        data: the file's bytes (a bytes-like object).
        path: the file, for the message.
    """
    head = bytes(data[:_HEADER_BYTES])
    size = _png_size(head) or _jpeg_size(head) or _codec_size(data, path)
    if size is not None and size[0] * size[1] > MAX_FRAME_PIXELS:
        raise FrameError(f"declares {size[0]} × {size[1]} pixels ({size[0] * size[1] / 1e6:.0f} megapixels), more "
                         f"than the {MAX_FRAME_PIXELS / 1e6:.0f} megapixels a frame may have; not decoded", path)


def decode_frame(arr: np.ndarray, path, dtype: torch.dtype = torch.float32, encoding: str | None = None,
                 channels: tuple[int, ...] | None = None) -> Tensor:
    """Stored pixels (:func:`read_array`) → linear floats ``(ch, H, W)``.

    Args:
        arr: ``(H, W)`` or ``(H, W, ch)`` as stored.
        path: the file they came from (for the messages; an ``.npy`` must hold floats).
        encoding: how the stored values map to linear light (:data:`ENCODINGS`; integers are first
            scaled by their range to [0, 1]); None: :func:`default_encoding` (sRGB for 8-bit files).
        channels: the channel counts accepted (default any).

    Raises:
        ValueError: an unknown ``encoding``.
        FrameError: integer ``.npy`` (no scale is defined for them), a channel count not in
            ``channels``, NaN or infinite values.
    """
    path = Path(path)
    encoding = default_encoding(arr) if encoding is None else check_encoding(encoding)
    if path.suffix.lower() == ".npy" and not np.issubdtype(arr.dtype, np.floating):
        raise FrameError(f"an .npy frame must hold floats (linear, 1.0 the white level), got {arr.dtype}; "
                         "integer frames belong in PNG or TIFF, whose bit depth gives the scale", path)
    count = 1 if arr.ndim == 2 else arr.shape[2]
    if channels is not None and count not in channels:
        raise FrameError(f"expected {' or '.join(map(str, channels))} channel(s), got {count} "
                         f"(stored shape {arr.shape}, channels last)", path)
    scale = float(np.iinfo(arr.dtype).max) if np.issubdtype(arr.dtype, np.integer) else 1.0
    t = torch.as_tensor(to_linear(np.ascontiguousarray(arr).astype(np.float64) / scale, encoding), dtype=dtype)
    if not bool(torch.isfinite(t).all()):
        raise FrameError(f"{int((~torch.isfinite(t)).sum())} NaN or infinite value(s)", path)
    return t.unsqueeze(0) if t.dim() == 2 else t.permute(2, 0, 1).contiguous()


def read_image(path, dtype: torch.dtype = torch.float32, encoding: str | None = None,
               channels: tuple[int, ...] | None = None) -> Tensor:
    """Image, RAW or ``.npy`` file → tensor ``(ch, H, W)`` of linear floats, RGB order
    (:func:`read_array`, then :func:`decode_frame` with ``encoding``, default by bit depth).

    Example:
        >>> import tempfile, pathlib
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "caf\\udce9.png"        # not valid UTF-8
        >>> _ = write_png(p, torch.full((3, 2, 2), 0.5), bits=16)
        >>> round(float(read_image(p)[0, 0, 0]), 4), tuple(read_image(p, channels=(3,)).shape)
        (0.5, (3, 2, 2))
        >>> _ = write_array(p, np.full((2, 2), 128, np.uint8))               # 8 bit: sRGB by default
        >>> round(float(read_image(p)[0, 0, 0]), 5), round(float(read_image(p, encoding="linear")[0, 0, 0]), 5)
        (0.21586, 0.50196)
    """
    return decode_frame(read_array(path), path, dtype, encoding, channels)


@dataclass(frozen=True)
class Exposure:
    """A frame's exposure from its EXIF tags: ``time`` (s), ``iso`` and ``f_number``; ``value`` is
    the light it records per unit radiance, time · ISO / f² (a frame's pixels scale with it)."""

    time: float
    iso: float
    f_number: float

    @property
    def value(self) -> float:
        return self.time * self.iso / self.f_number ** 2


_EXIF_IFD = 0x8769
EXPOSURE_TAGS = {"time": 0x829A, "iso": 0x8827, "f_number": 0x829D}   # ExposureTime, ISO, FNumber


def read_exposure_tags(path) -> dict[str, float]:
    """The EXIF exposure tags an image file carries, read with Pillow: a subset of ``time`` (s),
    ``iso`` and ``f_number`` (:data:`EXPOSURE_TAGS`; tags that are not finite positive numbers
    are left out). Empty for PNG, ``.npy`` and files without EXIF.

    Raises:
        FrameError: the header declares more than :data:`MAX_FRAME_PIXELS` pixels.
    """
    path = require_file(path, "image")
    if path.suffix.lower() == ".npy":
        return {}
    from PIL import Image, UnidentifiedImageError

    data = path.read_bytes()
    check_frame_size(data, path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)     # within MAX_FRAME_PIXELS
            with Image.open(io.BytesIO(data)) as img:
                exif = img.getexif()
                tags = {**exif, **exif.get_ifd(_EXIF_IFD)}
    except (UnidentifiedImageError, OSError, ValueError):
        return {}
    found = {}
    for name, tag in EXPOSURE_TAGS.items():
        v = tags.get(tag)
        try:
            v = float(v[0] if isinstance(v, tuple) else v)
        except (TypeError, ValueError, ZeroDivisionError):
            continue
        if np.isfinite(v) and v > 0:
            found[name] = v
    return found


def read_exposure(path) -> Exposure | None:
    """The EXIF exposure (time, ISO, f-number) of an image file (:func:`read_exposure_tags`); None
    when the file lacks any of the three (PNG, ``.npy``, or a JPEG/TIFF/DNG without all three).

    Example:
        >>> import tempfile, pathlib
        >>> read_exposure(write_npy(pathlib.Path(tempfile.mkdtemp()) / "a.npy", np.zeros((2, 2)))) is None
        True
    """
    tags = read_exposure_tags(path)
    return Exposure(**tags) if len(tags) == len(EXPOSURE_TAGS) else None


def _encoded(path: Path, arr: np.ndarray) -> bytes:
    import cv2

    if arr.ndim == 3 and arr.shape[2] >= 3:
        arr = np.ascontiguousarray(arr[..., [2, 1, 0] + ([3] if arr.shape[2] == 4 else [])])
    ok, buf = cv2.imencode(path.suffix or ".png", arr)
    if not ok:
        raise FrameError(f"could not encode a {arr.dtype} {arr.shape} image as {path.suffix or '.png'}", path)
    return buf.tobytes()


def write_array(path, arr: np.ndarray) -> Path:
    """Write stored pixels ``(H, W)`` or ``(H, W, ch)`` RGB(A) (uint8/uint16) in the format of the
    suffix, atomically."""
    from ..io import atomic_path

    path = Path(path)
    data = _encoded(path, arr)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path


def write_png(path, image: Tensor, bits: int = 8, encoding: str | None = None) -> Path:
    """Write linear ``(channels, H, W)`` in [0, 1] as an 8- or 16-bit PNG (atomically), encoded by
    ``encoding`` (default: what :func:`read_image` assumes for that depth, sRGB for 8 bit, linear for
    16, so a frame reads back as written; ``"linear"`` stores the values as given, e.g. display
    colors). Values outside [0, 1] are clipped."""
    if image.dim() != 3 or image.shape[0] not in (1, 3, 4):
        raise ValueError(f"image: expected (1|3|4, H, W), got {tuple(image.shape)}")
    if bits not in (8, 16):
        raise ValueError(f"bits: expected 8 or 16, got {bits!r}")
    encoding = ("srgb" if bits == 8 else "linear") if encoding is None else check_encoding(encoding)
    top = 255 if bits == 8 else 65535
    v = from_linear(image.detach().cpu().double().clamp(0, 1).numpy(), encoding)
    arr = np.round(v * top).astype(np.uint8 if bits == 8 else np.uint16)
    return write_array(path, arr[0] if arr.shape[0] == 1 else arr.transpose(1, 2, 0))


def write_npy(path, array: np.ndarray) -> Path:
    """Write an array as ``.npy``, atomically (frames: ``(H, W[, ch])`` floats, channels last)."""
    from ..io import atomic_path

    buf = io.BytesIO()
    np.save(buf, np.asarray(array))
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.getvalue())
    return Path(path)
