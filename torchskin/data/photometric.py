"""Photometric-stereo data sets: the UW course spheres (psm), Yale Face Database B, DiLiGenT normals.

Every loader returns tensors in the camera frame used throughout torchskin:
x right, y up, z towards the camera.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor

from ._text import read_text, require_file
from .images import read_image
from .normal_maps import load_normal_map


@dataclass(frozen=True)
class PhotometricSet:
    """Images ``(N, ch, H, W)`` under distant lights ``(N, 3)`` (unit, towards the light), and a mask."""

    images: Tensor
    lights: Tensor
    mask: Tensor
    names: tuple[str, ...]


def load_psm(root, name: str = "gray", dtype=torch.float32) -> PhotometricSet:
    """``psm/<name>/<name>.{0..N-1}.tga`` with ``psm/lights.txt`` (count, then one direction per line).

    The light file is already in the camera frame (checked against the gray
    sphere: photometric stereo with these directions matches its normals).
    """
    root = Path(root)
    path = require_file(root / "lights.txt", "psm lights")
    lines = [l.split() for l in read_text(path, "psm lights").splitlines() if l.strip()]
    if not lines or len(lines[0]) != 1 or not lines[0][0].isdigit():
        raise ValueError(f"{path}:1: expected the light count alone on the first line")
    count = int(lines[0][0])
    rows = []
    for lineno, fields in enumerate(lines[1:], 2):
        try:
            if len(fields) != 3:
                raise ValueError
            rows.append([float(f) for f in fields])
        except ValueError:
            raise ValueError(f"{path}:{lineno}: expected three numbers (a light direction)") from None
    if len(rows) != count:
        raise ValueError(f"{path}: announces {count} lights but lists {len(rows)}")
    lights = torch.tensor(rows, dtype=dtype)
    lights = lights / torch.linalg.vector_norm(lights, dim=1, keepdim=True)
    folder = root / name
    # the course data and Yale B store linear camera values, not sRGB
    images = [read_image(folder / f"{name}.{i}.tga", dtype, "linear") for i in range(lights.shape[0])]
    mask = read_image(folder / f"{name}.mask.tga", dtype, "linear").mean(0, keepdim=True) > 0.5
    return PhotometricSet(torch.stack(images), lights, mask, tuple(f"{name}.{i}" for i in range(len(images))))


def _sphere(height: int, width: int, cx: float, cy: float, radius: float, dtype) -> tuple[Tensor, Tensor]:
    # pixel (row, col) → (x right, y up) relative to the center, in radii
    yy, xx = torch.meshgrid(torch.arange(height, dtype=dtype), torch.arange(width, dtype=dtype), indexing="ij")
    nx, ny = (xx - cx) / radius, -(yy - cy) / radius
    r2 = nx ** 2 + ny ** 2
    return torch.stack((nx, ny, torch.sqrt((1 - r2).clamp_min(0)))), r2 < 1


def sphere_normals(size: int = 128, dtype=torch.float64) -> tuple[Tensor, Tensor]:
    """Unit normals ``(3, size, size)`` of a sphere filling the image, seen along its axis, and its mask ``(size, size)``.

    Example:
        >>> n, mask = sphere_normals(4)
        >>> [round(v, 4) for v in n[:, 1, 1].tolist()], int(mask.sum())     # (x, y, z) just up-left of center
        ([-0.25, 0.25, 0.9354], 12)
    """
    normals, mask = _sphere(size, size, (size - 1) / 2, (size - 1) / 2, size / 2, dtype)
    return normals * mask, mask


def sphere_from_mask(mask: Tensor) -> tuple[Tensor, float, float, float]:
    """Normals ``(3, H, W)`` of the sphere whose silhouette is ``mask (1, H, W)``, with its center and radius."""
    ys, xs = torch.nonzero(mask[0], as_tuple=True)
    cy, cx = ys.double().mean(), xs.double().mean()
    r = math.sqrt(ys.numel() / math.pi)
    normals, _ = _sphere(*mask.shape[-2:], float(cx), float(cy), r, torch.float64)
    return normals * mask, float(cx), float(cy), r


# a Yale B frame's file name ends in its light's azimuth and elevation in degrees: …A+035E-20.pgm
YALE_FRAME = re.compile(r"A([+-]\d{3})E([+-]\d{2})\.pgm$")


def load_yale(root, dtype=torch.float32, max_elevation: float = 90.0) -> PhotometricSet:
    """Yale Face Database B, one subject and pose: every ``*A±aaaE±ee.pgm`` in ``root``.

    Azimuth a and elevation e are relative to the camera axis, positive azimuth
    lighting the image's left: direction (−sin a cos e, sin e, cos a cos e).
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"Yale root: no such folder {root}")
    files = sorted(p for p in root.iterdir() if YALE_FRAME.search(p.name))
    if not files:
        raise FileNotFoundError(f"{root}: no Yale images named like '...A+050E-20.pgm'")
    images, lights, names = [], [], []
    for p in files:
        a, e = (math.radians(float(v)) for v in YALE_FRAME.search(p.name).groups())
        if abs(math.degrees(e)) > max_elevation:
            continue
        images.append(read_image(p, dtype, "linear"))
        lights.append((-math.sin(a) * math.cos(e), math.sin(e), math.cos(a) * math.cos(e)))
        names.append(p.stem)
    imgs = torch.stack(images)
    return PhotometricSet(imgs, torch.tensor(lights, dtype=dtype), torch.ones(1, *imgs.shape[-2:], dtype=torch.bool),
                          tuple(names))


def load_diligent_normals(folder, dtype=torch.float32) -> tuple[Tensor, Tensor]:
    """DiLiGenT ``normal_map.png`` (8 or 16 bit, n = 2·rgb/max − 1) and ``mask.png`` → ``(3, H, W), (1, H, W)``."""
    folder = Path(folder)
    return load_normal_map(require_file(folder / "normal_map.png", "DiLiGenT normals"),
                           require_file(folder / "mask.png", "DiLiGenT mask"), dtype=dtype)
