"""Per-pixel radiance curves of a multi-light capture, with their angles in the Beckmann frame.

Each pixel of normal N, seen by the orthographic camera along V = (0, 0, 1) (camera frame, z towards
the camera), gives one sample per light L: θ_i = ∠(N, L), θ_s = ∠(N, V) and φ_s, the angle in the
tangent plane between the projections of −L and V (conventions: Angles and frames). A sample is
left out (weight 0) when its light is below the pixel's horizon (N·L ≤ ``horizon``), when the frame
is saturated there, or when it is shadowed: darker than ``shadow`` × the pixel's Lambertian
expectation ρ̂ N·L, with ρ̂ the median of radiance / N·L over the pixel's other samples.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ..capture.light_capture import LightCapture
from ..fitting.arguments import check_count
from ..capture.photometry import photometric_stereo
from ..geometry import beckmann_angles

VIEW = (0.0, 0.0, 1.0)
CHANNELS = ("gray", "r", "g", "b")
NOISE = ("uniform", "relative", "shot")
REASONS = ("horizon", "saturated", "shadowed")


@dataclass(frozen=True)
class CurveOptions:
    """How samples are chosen: ``horizon`` (least N·L of a usable light), ``saturation`` (linear frame
    value, white = 1, at which a sample counts as saturated, in any channel), ``shadow`` (fraction of
    the Lambertian expectation below which a sample is shadowed; 0: none), ``min_lights`` (usable
    samples a pixel needs, else status ``no_data``), ``channel`` (``"gray"``, the mean of the
    channels, or ``"r"``/``"g"``/``"b"``) and ``noise``, the noise model that weights the samples
    (:func:`sample_weights`)."""

    horizon: float = 0.05
    saturation: float = 0.98
    shadow: float = 0.1
    min_lights: int = 6
    channel: str = "gray"
    noise: str = "shot"

    def __post_init__(self):
        if not 0 <= self.horizon < 1:
            raise ValueError(f"horizon: expected a cosine in [0, 1), got {self.horizon!r}")
        if not self.saturation > 0:
            raise ValueError(f"saturation: expected a positive linear value, got {self.saturation!r}")
        if not 0 <= self.shadow < 1:
            raise ValueError(f"shadow: expected a fraction in [0, 1), got {self.shadow!r}")
        check_count("min_lights", self.min_lights, 1, "a whole number")
        if self.channel not in CHANNELS:
            raise ValueError(f"channel: expected one of {', '.join(CHANNELS)}, got {self.channel!r}")
        if self.noise not in NOISE:
            raise ValueError(f"noise: expected one of {', '.join(NOISE)}, got {self.noise!r}")


@dataclass(frozen=True)
class PixelCurves:
    """The curves of ``P`` pixels under ``N`` lights: angles and ``radiance`` ``(P, N)``, ``usable``
    ``(P, N)`` bool (the samples a fit may use) and ``reasons``: for each of :data:`REASONS` the
    ``(P, N)`` samples left out for it (a sample counts under its first reason only)."""

    theta_i: Tensor
    theta_s: Tensor
    phi_s: Tensor
    radiance: Tensor
    usable: Tensor
    reasons: dict[str, Tensor]

    def counts(self) -> dict[str, int]:
        """Samples: ``total``, ``usable`` and the count left out for each reason."""
        return {"total": self.usable.numel(), "usable": int(self.usable.sum()),
                **{k: int(v.sum()) for k, v in self.reasons.items()}}


def pixel_angles(normals: Tensor, lights: Tensor, view=VIEW) -> tuple[Tensor, Tensor, Tensor]:
    """Beckmann angles ``(P, N)`` of pixels of unit ``normals (P, 3)`` under unit ``lights (N, 3)``
    seen from ``view`` (default the orthographic camera's (0, 0, 1)); θ_i may exceed π/2 (below the
    horizon).

    Example:
        >>> n = torch.tensor([[0.0, 0.0, 1.0]]); l = torch.tensor([[0.6, 0.0, 0.8]])
        >>> [round(float(a), 4) for a in pixel_angles(n, l)]        # retro plane: φ_s = π
        [0.6435, 0.0, 1.5708]
    """
    v = torch.as_tensor(view, dtype=normals.dtype, device=normals.device)
    return beckmann_angles(normals.unsqueeze(1), lights.to(normals).unsqueeze(0), v)


def capture_normals(capture: LightCapture) -> tuple[Tensor, Tensor]:
    """The capture's normals ``(3, H, W)`` and where they are usable ``(H, W)``: the stored map when
    there is one, else least-squares photometric stereo on the frames
    (:func:`torchskin.capture.photometric_stereo`, shadows and highlights rejected). A normal facing
    away from the camera (n_z ≤ 0) is not usable: the camera cannot see that surface."""
    if capture.normals is not None:
        n = capture.normals
        valid = capture.mask & (torch.linalg.vector_norm(n, dim=0) > 0.5)
    else:
        n, _, v = photometric_stereo(capture.radiance().unsqueeze(0), capture.lights, capture.mask[None, None])
        n, valid = n[0], v[0, 0]
    return n, valid & (n[2] > 0)


def _radiance(capture: LightCapture, frames: Tensor, channel: str) -> tuple[Tensor, Tensor]:
    """Stored frames ``(N, ch, P)`` → radiance ``(P, N)`` of ``channel`` and each sample's brightest
    stored value (over the channels)."""
    scaled = capture.radiance(frames)
    if channel == "gray" or frames.shape[1] == 1:
        values = scaled.mean(1)
    else:
        values = scaled[:, CHANNELS.index(channel) - 1]
    return values.T, frames.amax(1).T


def pixel_curves(capture: LightCapture, normals: Tensor, pixels: Tensor, options: CurveOptions = CurveOptions(),
                 dtype: torch.dtype = torch.float64) -> PixelCurves:
    """The curves of the flat pixel indices ``pixels (P,)`` (row-major in ``(H, W)``) with ``normals (3, H, W)``.

    Raises:
        ValueError: ``channel`` ``"r"``/``"g"``/``"b"`` on gray frames.
    """
    if options.channel != "gray" and capture.frames.shape[1] != 3:
        raise ValueError(f"channel: {options.channel!r} needs RGB frames, the capture's have "
                         f"{capture.frames.shape[1]} channel(s)")
    N, ch, H, W = capture.frames.shape
    frames = capture.frames.reshape(N, ch, H * W)[:, :, pixels].to(dtype)
    radiance, peak = _radiance(capture, frames, options.channel)
    n = normals.reshape(3, H * W)[:, pixels].T.to(dtype)
    lights = capture.lights.to(dtype)
    theta_i, theta_s, phi_s = pixel_angles(n, lights)
    cos_i = n @ lights.T
    below = cos_i <= options.horizon
    saturated = ~below & (peak >= options.saturation)
    lit = ~below & ~saturated
    ratio = torch.where(lit, radiance / cos_i.clamp_min(options.horizon), torch.full_like(radiance, torch.nan))
    albedo = torch.nanmedian(ratio, dim=1, keepdim=True).values
    shadowed = lit & (radiance < options.shadow * albedo * cos_i)
    usable = lit & ~shadowed
    # left-out samples keep angles in the models' domain; their weight is 0
    theta_i = torch.where(usable, theta_i, torch.zeros_like(theta_i))
    return PixelCurves(theta_i, theta_s.clamp(max=torch.pi / 2), phi_s,
                       torch.where(usable, radiance, torch.zeros_like(radiance)), usable,
                       {"horizon": below, "saturated": saturated, "shadowed": shadowed})


def sample_weights(radiance: Tensor, usable: Tensor, noise: str = "uniform") -> Tensor:
    """Least-squares weights ``(P, N)`` of samples: 1 / the noise variance the ``noise`` model gives
    them, up to a factor per pixel, 0 where not ``usable``.

    ``"uniform"``: one variance per pixel (weights 1). ``"relative"``: noise proportional to the
    value, σ ∝ I (weights 1/I²). ``"shot"``: photon noise, σ² ∝ I (weights 1/I). The variances are
    taken from the measured values (floored at 1 % of the pixel's median), which at a few percent of
    noise biases the fit by far less than its standard error. The standard errors of a fit are
    calibrated only when the model matches the capture's noise.

    Example:
        >>> w = sample_weights(torch.tensor([[0.5, 1.0, 2.0]]), torch.tensor([[True, True, False]]), "relative")
        >>> w.tolist()
        [[4.0, 1.0, 0.0]]
    """
    if noise not in NOISE:
        raise ValueError(f"noise: expected one of {', '.join(NOISE)}, got {noise!r}")
    if noise == "uniform":
        return usable.to(radiance.dtype)
    level = torch.where(usable, radiance, torch.full_like(radiance, torch.nan))
    floor = 0.01 * torch.nan_to_num(torch.nanmedian(level, dim=1, keepdim=True).values, nan=1.0).clamp_min(1e-12)
    value = radiance.clamp_min(floor)
    w = 1 / value ** 2 if noise == "relative" else 1 / value
    return torch.where(usable, w, torch.zeros_like(w))
