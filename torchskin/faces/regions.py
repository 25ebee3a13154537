"""Face regions (thesis §5.1): from ``regions.png`` when given, else found automatically.

Automatic regions: a face detector (:mod:`~torchskin.faces.face_detector`: YuNet with five
landmarks when ``yuface`` is installed, else OpenCV's bundled Haar cascade; no network) finds the
face on the flash frame. Its landmarks (or, from Haar, the box) place the face; the normal map
then refines two landmarks — the nose tip (the most camera-facing strong convex peak near the
detected one: maximum divergence of the normal field, i.e. minimum Laplacian of depth) and the
brow line (where the normals above the nose turn from facing down, under the brow ridge, to
facing up, on the forehead) — and the face's width comes from the skin mask at the nose-tip row
(or from the eyes' distance, or the Haar box, without a mask). Without a brow line the height
comes from the eyes-to-mouth distance (or from proportions after Haar). Forehead, cheeks and nose
are then placed by face proportions (:data:`~torchskin.faces.face_shape.REGION_BOXES`, in units of
the head's half-width and half-height, measured from the nose tip) and restricted to the skin
mask; the face is taken upright (the brow and width searches assume it too). ``left_cheek`` is
the cheek on the image's left.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from .._checks import check_shape
from .face_detector import FaceDetection, detect_faces, resolve_detector
from ..errors import FaceNotFoundError
from .face_shape import REGION_BOXES, REGION_LABELS, REGION_NAMES

# where the landmarks found below sit on the analytic face, in its coordinates: the detected nose
# tip's Y, the detected brow line's Y, the head width at the tip row and the Haar box's width per
# head half-width (medians over 30 varied FaceShape renders at 96 and 128 px, spreads 0.02, 0.015,
# 0.007 and 0.06)
TIP_Y = -0.181
BROW_Y = 0.262
TIP_ROW_WIDTH = 0.972
HAAR_WIDTH_PER_HALF_WIDTH = 2.25
HEIGHT_PER_WIDTH = 4 / 3
# YuNet on the same renders: its box's width per head half-width, the eyes' distance in head
# half-widths and the eyes' and mouth corners' mean Y (medians; spreads 0.04, 0.03, 0.02, 0.01)
YUNET_WIDTH_PER_HALF_WIDTH = 1.69
# the skin mask's width counts when it is within these factors of the box's (YuNet's box on a tight
# crop, padded, runs wide: Yale B02's mask at 112 px is 0.6 of it)
MASK_FIT = {"haar": (0.6, 1.6), "yunet": (0.5, 1.6)}
EYE_SPAN = 0.777
EYE_Y = 0.154
MOUTH_Y = -0.431
DETECTOR_NAMES = {"yunet": "YuNet", "haar": "the Haar cascade"}


@dataclass(frozen=True)
class FaceRegions:
    """Region labels ``(H, W)`` int64 (0 none, 1 forehead, 2 left cheek, 3 right cheek, 4 nose),
    how they were found (``"file"``, or the detector: ``"yunet"`` or ``"haar"``), the face box
    ``(x, y, w, h)`` in pixels, the nose tip ``(row, col)``, the brow row, the head's
    half-width/half-height in pixels, notes on any landmark that fell back to proportions, and the
    detector's landmarks ``(5, 2)`` ``(x, y)`` pixels (see
    :data:`~torchskin.faces.face_detector.LANDMARK_NAMES`; None from Haar or a file)."""

    labels: Tensor
    source: str
    box: tuple[int, int, int, int] | None = None
    nose_tip: tuple[float, float] | None = None
    brow_row: float | None = None
    half_size: tuple[float, float] | None = None
    notes: tuple[str, ...] = ()
    landmarks: Tensor | None = None

    def counts(self) -> dict[str, int]:
        return {name: int((self.labels == REGION_LABELS[name]).sum()) for name in REGION_NAMES}


def detect_face(flash: Tensor, *, subject: str | None = None, file=None, detector: str = "auto",
                min_fraction: float = 0.2, cascade: str = "haarcascade_frontalface_default.xml") -> FaceDetection:
    """The best face :func:`~torchskin.faces.face_detector.detect_faces` finds on a linear frame
    ``(ch, H, W)``: YuNet's most confident one, or the Haar cascade's largest.

    Raises:
        FaceNotFoundError: when the detector finds nothing (naming ``subject``, ``file`` and the detector).
    """
    check_shape(flash, "flash", ndim=3)
    name = resolve_detector(detector)
    found = detect_faces(flash, detector=name, min_fraction=min_fraction, cascade=cascade)
    if not found:
        raise FaceNotFoundError(subject, file, f"{DETECTOR_NAMES[name]} found no face")
    return found[0]


def detect_face_box(flash: Tensor, *, subject: str | None = None, file=None, min_fraction: float = 0.2,
                    cascade: str = "haarcascade_frontalface_default.xml",
                    detector: str = "auto") -> tuple[int, int, int, int]:
    """The box ``(x, y, w, h)`` in pixels of the best face on a linear frame ``(ch, H, W)``
    (:func:`detect_face`; the box may reach past the image's edges).

    Raises:
        FaceNotFoundError: when the detector finds nothing (naming ``subject`` and ``file``).

    Example:
        >>> detect_face_box(torch.zeros(3, 64, 64), subject="s1")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        torchskin.errors.FaceNotFoundError: subject 's1': ... found no face
    """
    return detect_face(flash, subject=subject, file=file, detector=detector, min_fraction=min_fraction,
                       cascade=cascade).box


def _smooth(img: Tensor, sigma: float) -> Tensor:
    """Gaussian blur of ``(C, H, W)`` (kornia's, replicate border)."""
    from kornia.filters import gaussian_blur2d

    k = 2 * int(math.ceil(3 * sigma)) + 1
    return gaussian_blur2d(img[None], (k, k), (sigma, sigma), border_type="replicate")[0]


def _tip_window(face: FaceDetection, half_w: float) -> tuple[float, float, float, float]:
    """Rows and columns ``(r0, r1, c0, c1)`` to search for the nose tip: around YuNet's nose
    landmark, else the Haar box's middle."""
    if face.landmarks is not None:
        col, row = (float(v) for v in face.landmarks[2])
        dc, dr = 0.3 * half_w, 0.3 * HEIGHT_PER_WIDTH * half_w
        return row - dr, row + dr, col - dc, col + dc
    x, y, w, h = face.box
    return y + 0.35 * h, y + 0.85 * h, x + 0.3 * w, x + 0.7 * w


def _nose_tip(normals: Tensor, valid: Tensor, window, sigma: float) -> tuple[int, int]:
    """The strongest convex peak of the normal field inside ``window`` (see :func:`_tip_window`),
    weighted by how squarely it faces the camera (n_z)."""
    n = _smooth(normals * valid, sigma)
    # divergence of (n_x, n_y) with y up (rows go down): convex peaks spread their normals out
    div = torch.gradient(n[0], dim=1)[0] - torch.gradient(n[1], dim=0)[0]
    H, W = div.shape
    inside = torch.zeros(H, W, dtype=torch.bool)
    r0, r1, c0, c1 = window
    inside[max(0, int(r0)):min(H, int(r1)), max(0, int(c0)):min(W, int(c1))] = True
    inside &= valid[0]
    if not bool(inside.any()):
        raise ValueError("no valid normals in the middle of the face")
    score = torch.where(inside, div * normals[2].clamp_min(0), torch.full_like(div, -math.inf))
    idx = int(score.flatten().argmax())
    return idx // W, idx % W


def _brow_row(normals: Tensor, valid: Tensor, tip: tuple[int, int], half_width: float, sigma: float) -> float | None:
    """The row above the tip where the normals of a strip over the nose bridge turn from facing
    down (under the brow ridge) to facing up (the forehead); None when there is no such turn."""
    row, col = tip
    half = max(1, int(0.12 * half_width))
    strip = (normals[1] * valid[0])[:, max(0, col - half):col + half + 1]
    ok = valid[0][:, max(0, col - half):col + half + 1]
    profile = strip.sum(1) / ok.sum(1).clamp_min(1)
    profile = _smooth(profile[None, :, None].expand(1, -1, 3).contiguous(), sigma)[0, :, 1]
    top = max(1, int(row - 1.2 * HEIGHT_PER_WIDTH * half_width))
    # walk up from the tip: first the nose ridge faces up, then (the nasion) down, then up again
    phase = 0
    for r in range(row, top - 1, -1):
        if phase == 0 and profile[r] > 0:
            phase = 1
        elif phase == 1 and profile[r] < 0:
            phase = 2
        elif phase == 2 and profile[r] >= 0:
            # interpolate the zero crossing between r and r + 1
            a, b = float(profile[r]), float(profile[r + 1])
            return r + a / (a - b) if a != b else float(r)
    return None


def _landmark_size(face: FaceDetection) -> tuple[float | None, float | None]:
    """The head's half-width (from the eyes' distance) and half-height (from the eyes-to-mouth
    height) in pixels by YuNet's landmarks; ``(None, None)`` without landmarks."""
    if face.landmarks is None:
        return None, None
    p = face.landmarks.double()
    span = float(torch.linalg.vector_norm(p[1] - p[0]))
    drop = float(p[3:5, 1].mean() - p[0:2, 1].mean())
    if span <= 0 or drop <= 0:
        return None, None
    return span / EYE_SPAN, drop / (EYE_Y - MOUTH_Y)


def _face_size(face, n, valid, skin, tip, sigma, mask_given) -> tuple[float, float, float | None, list[str]]:
    """The head's half-width and half-height in pixels, the brow row (None when not used) and notes."""
    lm_w, lm_h = _landmark_size(face)
    box_w = face.box[2] / (HAAR_WIDTH_PER_HALF_WIDTH if face.landmarks is None else YUNET_WIDTH_PER_HALF_WIDTH)
    half_w = lm_w if lm_w is not None else box_w
    notes = []
    if mask_given:
        cols = torch.nonzero(skin[0, tip[0]]).flatten()
        if cols.numel():
            span = (int(cols.max()) - int(cols.min()) + 1) / 2 / TIP_ROW_WIDTH
            # checked against the box: on tight crops (Yale B) the eyes' distance misleads more
            lo, hi = MASK_FIT[face.detector]
            if lo * box_w <= span <= hi * box_w:
                half_w = span
            else:
                notes.append(f"skin-mask width {2 * span:.0f} px at the nose tip does not fit the face box; "
                             f"width from {'the Haar box' if lm_w is None else 'the eyes'}")
    brow = _brow_row(n, valid, tip, half_w, sigma)
    if brow is not None and 1.0 <= (tip[0] - brow) / (BROW_Y - TIP_Y) / half_w <= 1.7:
        return half_w, (tip[0] - brow) / (BROW_Y - TIP_Y), brow, notes
    why = ("no brow line in the normal map" if brow is None else
           f"brow line {tip[0] - brow:.1f} px above the nose tip gives an implausible face height")
    if lm_h is not None and 1.0 <= lm_h / half_w <= 1.7:
        half_h, by = lm_h, "the eyes and mouth"
    else:
        half_h, by = HEIGHT_PER_WIDTH * half_w, "proportions"
    notes.append(f"{why}; height from {by}")
    return half_w, half_h, None, notes


def automatic_regions(flash: Tensor, normals: Tensor, mask: Tensor | None = None, *, subject: str | None = None,
                      file=None, detector: str = "auto") -> FaceRegions:
    """Forehead, cheeks and nose of one face from its flash frame and normal map.

    Args:
        flash: ``(ch, H, W)`` linear flash frame (for the face detector).
        normals: ``(3, H, W)`` unit normals (camera frame), zero where unknown.
        mask: optional ``(1, H, W)`` skin mask; regions never leave it.
        subject, file: named in a :class:`FaceNotFoundError`.
        detector: ``"auto"``, ``"yunet"`` or ``"haar"`` (:func:`~torchskin.faces.face_detector.detect_faces`).

    Example:
        >>> from torchskin.faces.face_shape import FaceShape, render_face
        >>> g = render_face(FaceShape(), 96)
        >>> flash = g.albedo * g.normals[2:3].clamp_min(0)
        >>> r = automatic_regions(flash, g.normals, g.skin)
        >>> sorted(region_iou(r.labels, g.regions).values())[0] > 0.6
        True
    """
    check_shape(flash, "flash", ndim=3)
    check_shape(normals, "normals", ndim=3)
    if normals.shape[0] != 3 or normals.shape[-2:] != flash.shape[-2:]:
        raise ValueError(f"normals: expected (3, {flash.shape[-2]}, {flash.shape[-1]}), got {tuple(normals.shape)}")
    H, W = normals.shape[-2:]
    n = normals.detach().double().cpu()
    valid = (torch.linalg.vector_norm(n, dim=0, keepdim=True) > 0.5) & (n[2:3] > 0)
    skin = valid if mask is None else valid & mask.bool().cpu().reshape(1, H, W)
    face = detect_face(flash, subject=subject, file=file, detector=detector)
    lm_w, _ = _landmark_size(face)
    sigma = max(0.8, 0.02 * face.box[2])
    try:
        tip = _nose_tip(n, valid, _tip_window(face, lm_w or face.box[2] / HAAR_WIDTH_PER_HALF_WIDTH), sigma)
    except ValueError as exc:
        raise FaceNotFoundError(subject, file, f"face box {face.box} found, but {exc}") from None
    half_w, half_h, brow, notes = _face_size(face, n, valid, skin, tip, sigma, mask is not None)
    X = (torch.arange(W, dtype=torch.float64)[None, :] - tip[1]) / half_w
    Y = TIP_Y + (tip[0] - torch.arange(H, dtype=torch.float64)[:, None]) / half_h
    labels = torch.zeros(H, W, dtype=torch.int64)
    for name, ((x0, x1), (y0, y1)) in REGION_BOXES.items():
        inside = (X >= x0) & (X <= x1) & (Y >= y0) & (Y <= y1) & skin[0]
        labels[inside] = REGION_LABELS[name]
    return FaceRegions(labels.to(normals.device), face.detector, face.box, (float(tip[0]), float(tip[1])), brow,
                       (float(half_w), float(half_h)), tuple(notes), face.landmarks)


def face_regions(frames, normals: Tensor | None = None, mask: Tensor | None = None) -> FaceRegions:
    """Regions of one loaded subject (:class:`~torchskin.faces.dataset.SubjectFrames`): its
    ``regions`` file when it has one, else :func:`automatic_regions` on its flash frame with
    ``normals`` (default: the subject's normal map) and ``mask`` (default: the subject's mask)."""
    if frames.regions is not None:
        return FaceRegions(frames.regions, "file")
    n = normals if normals is not None else frames.normals
    if n is None:
        raise ValueError(f"subject {frames.subject!r}: automatic regions need normals (none given, no normals file)")
    m = mask if mask is not None else frames.mask
    return automatic_regions(frames.images["flash_cross"], n, m, subject=frames.subject,
                             file=frames.files.get("flash_cross"))


def region_iou(labels: Tensor, truth: Tensor) -> dict[str, float]:
    """Intersection over union per region name of two ``(H, W)`` label maps (NaN where both are empty).

    Example:
        >>> a = torch.zeros(4, 4, dtype=torch.long); a[:2] = 1
        >>> b = torch.zeros(4, 4, dtype=torch.long); b[:1] = 1
        >>> region_iou(a, b)["forehead"]
        0.5
    """
    if labels.shape != truth.shape:
        raise ValueError(f"truth: expected the shape of labels {tuple(labels.shape)}, got {tuple(truth.shape)}")
    out = {}
    for name in REGION_NAMES:
        a, b = labels == REGION_LABELS[name], truth == REGION_LABELS[name]
        union = int((a | b).sum())
        out[name] = float("nan") if union == 0 else int((a & b).sum()) / union
    return out
