"""A built-in analytic face: head ellipsoid plus Gaussian brow, nose, cheeks, chin and eye sockets,
with normals in closed form, ground-truth region labels and a face-like albedo pattern.

Face coordinates ``(X, Y)`` are the head ellipse's: X ∈ [−1, 1] across (image right), Y ∈ [−1, 1]
up. The surface is ``S(X, Y) = (a X, b Y, a h(X, Y))`` with

    h = c √(1 − X² − Y²) + Σ_k h_k exp(−(X − X_k)²/(2 σx_k²) − (Y − Y_k)²/(2 σy_k²)),

its normal ∝ (−h_X, −(a/b) h_Y, 1), turned by the head pose R (yaw, pitch, roll) and seen
orthographically along +z (camera frame: x right, y up, z to the camera). Image coordinates are
normalized by half the smaller image side. Left and right are the image's: ``left_cheek`` is the
cheek on the image's left (the subject's right cheek).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch
from torch import Tensor

REGION_NAMES = ("forehead", "left_cheek", "right_cheek", "nose")
REGION_LABELS = {name: i + 1 for i, name in enumerate(REGION_NAMES)}

# ground-truth regions in face coordinates: (X range, Y range); the cheeks mirror each other
REGION_BOXES = {
    "forehead": ((-0.42, 0.42), (0.33, 0.62)),
    "left_cheek": ((-0.66, -0.22), (-0.40, -0.02)),
    "right_cheek": ((0.22, 0.66), (-0.40, -0.02)),
    "nose": ((-0.11, 0.11), (-0.27, 0.08)),
}


@dataclass(frozen=True)
class FaceShape:
    """Proportions and pose of one analytic face (lengths in face units unless stated).

    Args:
        center: head center in normalized image coordinates (x right, y up).
        half_width, half_height: head ellipse semi-axes a, b in normalized image units.
        depth: ellipsoid depth c relative to a.
        nose_height, nose_tip: nose prominence and the Y of its tip.
        brow_height, brow_y: brow-ridge prominence and height.
        forehead_height: the forehead's bulge (it turns the forehead towards the camera).
        cheek_height, chin_height: prominence of cheekbones and chin.
        socket_depth: depth of the eye sockets.
        hairline: Y above which hair covers the head.
        yaw, pitch, roll: head pose in radians (about y, x and z).
    """

    center: tuple[float, float] = (0.0, 0.0)
    half_width: float = 0.6
    half_height: float = 0.8
    depth: float = 0.9
    nose_height: float = 0.16
    nose_tip: float = -0.2
    brow_height: float = 0.05
    forehead_height: float = 0.07
    brow_y: float = 0.28
    cheek_height: float = 0.05
    chin_height: float = 0.05
    socket_depth: float = 0.07
    hairline: float = 0.72
    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0

    def bumps(self) -> list[tuple[float, float, float, float, float]]:
        """``(height, X, Y, σx, σy)`` of every Gaussian feature."""
        tip = self.nose_tip
        out = [
            (0.6 * self.nose_height, 0.0, tip + 0.12, 0.055, 0.14),                    # nose ridge, rising to the tip
            (0.7 * self.nose_height, 0.0, tip, 0.075, 0.065),                          # nose tip
            (self.brow_height, 0.0, self.brow_y, 0.42, 0.055),                          # brow ridge
            (self.forehead_height, 0.0, 0.56, 0.4, 0.16),                                # forehead bulge
            (-self.socket_depth, -0.33, 0.13, 0.13, 0.075),                             # eye sockets
            (-self.socket_depth, 0.33, 0.13, 0.13, 0.075),
            (self.cheek_height, -0.42, -0.12, 0.17, 0.14),                              # cheekbones
            (self.cheek_height, 0.42, -0.12, 0.17, 0.14),
            (self.chin_height, 0.0, -0.74, 0.2, 0.1),                                   # chin
        ]
        return out

    def rotation(self, dtype=torch.float64) -> Tensor:
        """The pose R = R_z(roll) R_x(pitch) R_y(yaw) ``(3, 3)``."""
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        cr, sr = math.cos(self.roll), math.sin(self.roll)
        ry = torch.tensor([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]], dtype=dtype)
        rx = torch.tensor([[1, 0, 0], [0, cp, -sp], [0, sp, cp]], dtype=dtype)
        rz = torch.tensor([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]], dtype=dtype)
        return rz @ rx @ ry

    def varied(self, generator: torch.Generator, scale: float = 0.05, proportions: float = 0.08,
               pose_deg: float = 4.0, shift: float = 0.03) -> "FaceShape":
        """A random neighbor: size ±``scale``, proportions ±``proportions`` (relative), pose up
        to ±``pose_deg`` degrees, center ±``shift``."""
        def u():
            return float(torch.rand((), generator=generator, dtype=torch.float64)) * 2 - 1

        k = 1 + scale * u()
        pose = math.radians(pose_deg)
        return replace(
            self, center=(self.center[0] + shift * u(), self.center[1] + shift * u()),
            half_width=self.half_width * k, half_height=self.half_height * k * (1 + proportions * u()),
            depth=self.depth * (1 + proportions * u()), nose_height=self.nose_height * (1 + 2 * proportions * u()),
            nose_tip=self.nose_tip + 0.2 * proportions * u(), cheek_height=self.cheek_height * (1 + 2 * proportions * u()),
            chin_height=self.chin_height * (1 + 2 * proportions * u()),
            yaw=self.yaw + pose * u(), pitch=self.pitch + 0.7 * pose * u(), roll=self.roll + 0.5 * pose * u())


def face_height(shape: FaceShape, X: Tensor, Y: Tensor, rim: float = 1e-3) -> tuple[Tensor, Tensor, Tensor]:
    """``h, ∂h/∂X, ∂h/∂Y`` of the face surface (closed form; the ellipsoid is held at its rim
    value ``rim`` of 1 − X² − Y² so that the slope stays finite)."""
    rho = (1 - X * X - Y * Y).clamp_min(rim)
    root = torch.sqrt(rho)
    h = shape.depth * root
    hx = -shape.depth * X / root
    hy = -shape.depth * Y / root
    for height, mx, my, sx, sy in shape.bumps():
        g = height * torch.exp(-(X - mx) ** 2 / (2 * sx * sx) - (Y - my) ** 2 / (2 * sy * sy))
        h = h + g
        hx = hx - g * (X - mx) / (sx * sx)
        hy = hy - g * (Y - my) / (sy * sy)
    return h, hx, hy


@dataclass(frozen=True)
class FaceGeometry:
    """A rendered analytic face: ``normals (3, H, W)`` (zero off the head), ``head (1, H, W)``,
    ``skin (1, H, W)`` (head minus eyes, brows, lips and hair), ``regions (H, W)`` int64 labels
    (0 none, 1 forehead, 2 left cheek, 3 right cheek, 4 nose), ``albedo (3, H, W)`` a face-like
    multiplier of the skin color (dark eyes, brows and hair, red lips) and the face coordinates
    ``X, Y (H, W)`` of every pixel."""

    normals: Tensor
    head: Tensor
    skin: Tensor
    regions: Tensor
    albedo: Tensor
    X: Tensor
    Y: Tensor


def _ellipse(X, Y, cx, cy, rx, ry) -> Tensor:
    return ((X - cx) / rx) ** 2 + ((Y - cy) / ry) ** 2 < 1


def render_face(shape: FaceShape, size: int | tuple[int, int], iterations: int = 12,
                dtype=torch.float64) -> FaceGeometry:
    """Ray-cast ``shape`` into an image of ``size`` (H, W) pixels.

    The pixel ↔ face-coordinate map is solved by fixed-point iteration on the depth (the pose is
    small); pixels where it does not settle (the silhouette of a turned head) are left off the head.

    Example:
        >>> g = render_face(FaceShape(), 64)
        >>> g.normals.shape, int(g.regions.max())
        (torch.Size([3, 64, 64]), 4)
        >>> bool((g.normals[2][g.head[0]] > 0).all())
        True
    """
    H, W = (size, size) if isinstance(size, int) else size
    if H < 16 or W < 16:
        raise ValueError(f"size: expected at least 16 × 16 pixels, got {H} × {W}")
    half = min(H, W) / 2
    ys, xs = torch.meshgrid(torch.arange(H, dtype=dtype), torch.arange(W, dtype=dtype), indexing="ij")
    x = (xs - (W - 1) / 2) / half - shape.center[0]
    y = ((H - 1) / 2 - ys) / half - shape.center[1]
    X, Y, step = _ray_cast(shape, x, y, iterations)
    a, b = shape.half_width, shape.half_height
    _, hx, hy = face_height(shape, X, Y)
    nf = torch.stack((-hx, -(a / b) * hy, torch.ones_like(hx)))
    nf = nf / torch.linalg.vector_norm(nf, dim=0, keepdim=True)
    n = torch.einsum("ij,jhw->ihw", shape.rotation(dtype), nf)
    head = (X * X + Y * Y < 0.985) & (step < 1e-4) & (n[2] > 0.02)
    albedo, skin = _albedo_and_skin(shape, X, Y, head)
    return FaceGeometry(n * head, head[None], skin[None], _regions(X, Y, skin), albedo, X * head, Y * head)


def _ray_cast(shape: FaceShape, x: Tensor, y: Tensor, iterations: int) -> tuple[Tensor, Tensor, Tensor]:
    """Face coordinates ``X, Y (H, W)`` of the pixels at normalized image coordinates ``x, y``, by
    fixed-point iteration on the depth, and the last iteration's depth change ``(H, W)``."""
    a, b = shape.half_width, shape.half_height
    R = shape.rotation(x.dtype)
    Rt = R.T
    t = torch.full_like(x, a * shape.depth)
    for _ in range(iterations):
        local = Rt[:, 0, None, None] * x + Rt[:, 1, None, None] * y + Rt[:, 2, None, None] * t
        X, Y = local[0] / a, local[1] / b
        h, _, _ = face_height(shape, X, Y)
        t_new = R[2, 0] * a * X + R[2, 1] * b * Y + R[2, 2] * a * h
        step = (t_new - t).abs()
        t = t_new
    local = Rt[:, 0, None, None] * x + Rt[:, 1, None, None] * y + Rt[:, 2, None, None] * t
    return local[0] / a, local[1] / b, step


def _albedo_and_skin(shape: FaceShape, X: Tensor, Y: Tensor, head: Tensor) -> tuple[Tensor, Tensor]:
    """The face-like albedo ``(3, H, W)`` (eyes, brows, lips, nostrils and hair darker than the
    skin) and the skin ``(H, W)``: the head less those features."""
    features = {
        "eyes": _ellipse(X, Y, -0.33, 0.13, 0.14, 0.055) | _ellipse(X, Y, 0.33, 0.13, 0.14, 0.055),
        "brows": ((Y - shape.brow_y + 0.01).abs() < 0.035) & (X.abs() > 0.12) & (X.abs() < 0.52),
        "lips": _ellipse(X, Y, 0.0, -0.5, 0.22, 0.06),
        "nostrils": _ellipse(X, Y, -0.05, shape.nose_tip - 0.07, 0.035, 0.02)
        | _ellipse(X, Y, 0.05, shape.nose_tip - 0.07, 0.035, 0.02),
        "hair": Y > shape.hairline,
    }
    albedo = torch.ones(3, *X.shape, dtype=X.dtype)
    for name, color in (("eyes", (0.12, 0.12, 0.14)), ("brows", (0.25, 0.22, 0.2)), ("lips", (0.75, 0.45, 0.5)),
                         ("nostrils", (0.2, 0.18, 0.18)), ("hair", (0.1, 0.09, 0.08))):
        m = features[name]
        albedo = torch.where(m, torch.tensor(color, dtype=X.dtype)[:, None, None], albedo)
    skin = head.clone()
    for m in features.values():
        skin &= ~m
    return albedo * head, skin


def _regions(X: Tensor, Y: Tensor, skin: Tensor) -> Tensor:
    """Ground-truth region labels ``(H, W)`` int64 (:data:`REGION_LABELS`; 0 off the regions)."""
    regions = torch.zeros(X.shape, dtype=torch.int64)
    for name, ((x0, x1), (y0, y1)) in REGION_BOXES.items():
        inside = (X >= x0) & (X <= x1) & (Y >= y0) & (Y <= y1) & skin
        regions[inside] = REGION_LABELS[name]
    return regions
