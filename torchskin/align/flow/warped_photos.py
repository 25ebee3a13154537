"""Pairs of real photographs for measuring the optical flow: one frame warped by a known flow, the
truth in the warp convention (``reference = warp(moving, truth)``, then noise on both frames), and
where the error counts (the face).

- :func:`real_pairs`: FairFace portraits (``fairface_sample``, sRGB JPEG decoded to linear) and
  frontally lit Yale B02 frames (:data:`YALE_FRAMES`), each moved by :func:`known_motion`.
- :func:`gradient_pairs`: the same photographs lit by a gradient, as a light stage's spherical
  gradients light a face: multiplied by linear ramps (:data:`RAMPS`) from :data:`RAMP_LOW` to 1
  across the face (the contrast of a pattern P = (1 + ω)/2), and the Yale B02 frames lit from the
  side (|azimuth| ≥ :data:`SIDE_AZIMUTH`°).
- :func:`relit_pairs`: pairs of Yale B02 frames under two lights ≤ 25° apart, the subject's own
  motion between the exposures composed into the truth.

The data folder is laid out as in the data README (``fairface_sample/``, ``yaleB02/``).
"""
from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor

from torchskin.align.flow.global_stage import global_flow
from torchskin.data.images import read_image
from torchskin.data.photometric import YALE_FRAME, load_yale
from torchskin.geometry.warp import compose_flows, pixel_grid, warp

YALE_FRAMES = ("A+000E+00", "A+000E+20", "A+000E-20", "A+010E+00", "A-010E+00", "A+020E-10", "A-020E+10",
               "A+025E+00")
# the bright side of each ramp
RAMPS = ("left", "right", "top")
RAMP_LOW = 0.05
SIDE_AZIMUTH = 50.0
NOISE = 0.01
# the relit pairs that are checked on every change: every k-th of them, as many
RELIT_SAMPLE = 8


def _bicubic_field(H: int, W: int, g: torch.Generator) -> Tensor:
    """``(1, 2, H, W)``: a smooth field, the bicubic interpolation of random displacements in [−1, 1] on a
    4 × 4 grid drawn from ``g``."""
    return F.interpolate(torch.rand(1, 2, 4, 4, generator=g) * 2 - 1, size=(H, W), mode="bicubic", align_corners=True)


def known_motion(H: int, W: int, g: torch.Generator, smooth: float = 5.0, degrees: float = 3.0) -> Tensor:
    """``(1, 2, H, W)``: a smooth bicubic field of largest displacement ≤ ``smooth`` px plus a rotation
    of ≤ ``degrees`` about the frame center, both drawn from ``g``."""
    field = _bicubic_field(H, W, g)
    field = field * (smooth * float(torch.rand(1, generator=g)) / field.norm(dim=1).amax())
    ang = math.radians(degrees * float(torch.rand(1, generator=g) * 2 - 1))
    xs, ys = pixel_grid(torch.zeros(1, 2, H, W))
    x0, y0 = xs - (W - 1) / 2, ys - (H - 1) / 2
    rot = torch.stack([math.cos(ang) * x0 - math.sin(ang) * y0 - x0, math.sin(ang) * x0 + math.cos(ang) * y0 - y0])
    return field + rot[None]


def fairface_frames(root: Path, count: int) -> list[tuple[str, Tensor, Tensor]]:
    """The first ``count`` FairFace portraits as ``(name, (1, 3, H, W) linear RGB, (1, 1, H, W) face)``,
    the face an ellipse in the middle of the portrait (the crops are centered on the face)."""
    files = sorted((Path(root) / "fairface_sample").glob("fairface_*.jpg"))[:count]
    if not files and count:
        raise FileNotFoundError(f"{Path(root) / 'fairface_sample'}: no FairFace portraits fairface_*.jpg")
    out = []
    for f in files:
        rgb = read_image(f, channels=(3,))[None]
        H, W = rgb.shape[-2:]
        xs, ys = pixel_grid(torch.zeros(1, 2, H, W))
        face = ((xs - 0.5 * W) / (0.2 * W)) ** 2 + ((ys - 0.45 * H) / (0.27 * H)) ** 2 <= 1
        out.append((f.stem, rgb, face[None, None]))
    return out


def _yale_read(folder: Path, tag: str) -> Tensor:
    return read_image(folder / f"yaleB02_P00{tag}.pgm", encoding="linear")[None]


def yale_face(folder: Path) -> Tensor:
    """``(1, 1, H, W)``: the lit face of the frontal Yale B02 frame, 12 px off the border."""
    face = F.avg_pool2d(_yale_read(folder, "A+000E+00"), 9, 1, 4) > 0.15
    face[..., :12, :] = face[..., -12:, :] = face[..., :12] = face[..., -12:] = False
    return face


def yale_frames(root: Path, tags) -> list[tuple[str, Tensor, Tensor]]:
    """The Yale B02 frames of ``tags`` (``"A+000E+00"``, …) as ``(name, (1, 1, H, W), face)``."""
    folder = Path(root) / "yaleB02"
    if not (folder / "yaleB02_P00A+000E+00.pgm").exists():
        raise FileNotFoundError(f"{folder}: no Yale B02 frames yaleB02_P00A+000E+00.pgm")
    face = yale_face(folder)
    return [(f"yaleB02 {tag}", _yale_read(folder, tag), face) for tag in tags]


def side_lit_tags(root: Path) -> list[str]:
    """The tags of the Yale B02 frames lit from |azimuth| ≥ :data:`SIDE_AZIMUTH`°, sorted."""
    found = (YALE_FRAME.search(p.name) for p in (Path(root) / "yaleB02").iterdir())
    return sorted(m.group(0)[:-4] for m in found if m and abs(int(m.group(1))) >= SIDE_AZIMUTH)


def warped_pairs(frames, noise: float = NOISE):
    """``(group, (reference, moving, truth, face))`` for ``(group, moving, face)`` frames, the k-th moved
    by :func:`known_motion` drawn from seed k, noise σ ``noise`` on both frames."""
    for k, (group, moving, face) in enumerate(frames):
        g = torch.Generator().manual_seed(k)
        truth = known_motion(*moving.shape[-2:], g)
        reference = warp(moving, truth) + noise * torch.randn(moving.shape, generator=g)
        yield group, (reference, moving + noise * torch.randn(moving.shape, generator=g), truth, face)


def real_pairs(root: Path, portraits: int, yale: int, noise: float = NOISE):
    """Warped pairs (:func:`warped_pairs`) of the first ``portraits`` FairFace portraits (group
    ``"fairface"``) and the first ``yale`` of :data:`YALE_FRAMES` (group ``"yale"``)."""
    frames = fairface_frames(root, portraits) + yale_frames(root, YALE_FRAMES[:yale])
    return warped_pairs([("yale" if name.startswith("yale") else "fairface", img, face)
                         for name, img, face in frames], noise)


def ramp(face: Tensor, bright: str, low: float = RAMP_LOW) -> Tensor:
    """``(1, 1, H, W)`` linear in x (``bright`` ``"left"`` or ``"right"``) or y (``"top"``), from ``low``
    on one side of the face's bounding box to 1 on the ``bright`` side, constant beyond it."""
    if bright not in RAMPS:
        raise ValueError(f"bright: expected one of {RAMPS}, got {bright!r}")
    inside = face[0, 0].any(1 if bright == "top" else 0).nonzero().flatten()       # rows or columns
    lo, hi = float(inside[0]), float(inside[-1])
    H, W = face.shape[-2:]
    xs, ys = pixel_grid(torch.zeros(1, 2, H, W))
    t = (((ys if bright == "top" else xs) - lo) / (hi - lo)).clamp(0, 1)
    t = 1 - t if bright in ("left", "top") else t
    return (low + (1 - low) * t)[None, None]


def gradient_pairs(root: Path, portraits: int, yale: int, noise: float = NOISE):
    """Warped pairs (:func:`warped_pairs`) of frames lit by a gradient: the first ``portraits`` FairFace
    portraits (group ``"fairface ramp"``) and the first ``yale`` of :data:`YALE_FRAMES` (``"yale ramp"``),
    each under every ramp of :data:`RAMPS`, and every side-lit Yale B02 frame (``"yale side-lit"``,
    :func:`side_lit_tags`)."""
    frames = [(f"{'yale' if name.startswith('yale') else 'fairface'} ramp", img * ramp(face, bright), face)
              for name, img, face in fairface_frames(root, portraits) + yale_frames(root, YALE_FRAMES[:yale])
              for bright in RAMPS]
    frames += [("yale side-lit", img, face) for _, img, face in yale_frames(root, side_lit_tags(root))]
    return warped_pairs(frames, noise)


def relit_pairs(root: Path, count: int | None = None) -> list[tuple[Tensor, Tensor, Tensor, Tensor]]:
    """``(reference, moving, truth, face)`` for the pairs of Yale B02 frames under two lights ≤ 25° apart,
    both within 35° of frontal (``count``: every k-th pair, as many; None: all). The frames themselves are
    misregistered (the subject moved between exposures): that motion, measured as a global similarity
    map, is composed with a known smooth flow up to 5 px into the truth; ``reference = warp(a, known)``."""
    folder = Path(root) / "yaleB02"
    ys = load_yale(folder, torch.float32)
    L, names = ys.lights, ys.names
    ang = torch.rad2deg(torch.acos((L @ L.T).clamp(-1, 1)))
    frontal = L[:, 2] > math.cos(math.radians(35))
    pairs = [(i, j) for i in range(len(names)) for j in range(i + 1, len(names))
             if ang[i, j] <= 25 and frontal[i] and frontal[j]]
    if count is not None:
        pairs = pairs[::max(1, len(pairs) // count)][:count]
    face = yale_face(folder)
    H, W = face.shape[-2:]
    out = []
    for k, (i, j) in enumerate(pairs):
        a, b = ys.images[i][None], ys.images[j][None]
        own = global_flow(a, b, "similarity")
        known = _bicubic_field(H, W, torch.Generator().manual_seed(k))
        known = known * (5.0 / known.norm(dim=1).amax())
        out.append((warp(a, known), b, compose_flows(own, known), face))
    return out
