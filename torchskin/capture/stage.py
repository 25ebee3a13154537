"""The light stage's hardware (thesis ch. 4, conventions: Spherical gradient illumination): an LED dome with spherical-gradient patterns and a
flash beside the camera, with its 1/(1 + k r²) fall-off. Batched and device-movable, like PyTorch3D's
``TensorProperties``: one stage for a whole batch, or per batch item its own LED directions, flash
offset and fall-off.

Camera frame: x right, y up, z towards the camera; orthographic view along +z.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch
from torch import Tensor

from .sphere_points import fibonacci_sphere, icosphere

GRADIENTS = ("X", "Y", "Z", "Xc", "Yc", "Zc", "C")
# the cross- and co-polarized flash frames
FLASH = ("flash_cross", "flash_co")
FRAMES = GRADIENTS + FLASH


def flash_falloff_map(height: int, width: int, falloff, dtype=torch.float64, device=None) -> Tensor:
    """The flash's fall-off 1/(1 + k r²), r the distance from the image center in half-widths (the
    corners at r = √2): ``(1, 1, H, W)`` for one k ≥ 0, ``(K, 1, H, W)`` for a tensor of ``K`` values
    (per batch item, or candidates); ``falloff`` may carry a gradient.

    Example:
        >>> f = flash_falloff_map(3, 3, 0.5)
        >>> [round(float(v), 3) for v in (f[0, 0, 1, 1], f[0, 0, 0, 1], f[0, 0, 0, 0])]
        [1.0, 0.667, 0.5]
        >>> tuple(flash_falloff_map(3, 3, torch.tensor([0.0, 0.5])).shape)
        (2, 1, 3, 3)
    """
    ys, xs = torch.meshgrid(torch.linspace(-1, 1, height, dtype=dtype, device=device),
                            torch.linspace(-1, 1, width, dtype=dtype, device=device), indexing="ij")
    k = torch.as_tensor(falloff, dtype=dtype, device=device)
    if k.dim() > 1:
        raise ValueError(f"falloff: expected a number or a (K,) tensor, got shape {tuple(k.shape)}")
    return 1 / (1 + k.reshape(-1, 1, 1, 1) * (xs ** 2 + ys ** 2))


def _check_falloff(falloff, batch: tuple) -> None:
    k = torch.as_tensor(falloff)
    if k.dim() > 1 or (k.dim() == 1 and tuple(k.shape) != batch) or not bool(torch.isfinite(k).all()) \
            or bool((k < 0).any()):
        raise ValueError(f"flash_falloff: expected a finite k ≥ 0 or one per batch item {batch}, got "
                         f"{falloff if k.dim() == 0 else tuple(k.shape)}")


@dataclass
class LightStage:
    """LED directions (towards the LEDs), the solid angle each stands for, and the flash.

    ``dome`` builds the thesis's rig: 40 LEDs at geodesic-sphere vertices over the
    camera-facing hemisphere of a 1.58 m dome. The back half of the sphere is
    missing and the LEDs are discrete, which is what biases the normals.
    ``ideal`` covers the whole sphere.

    Attributes:
        led_directions: ``(N, 3)`` for every batch item, or ``(B, N, 3)`` per item.
        solid_angle: the solid angle each LED stands for.
        flash_offset: the flash's (x, y) offset from the lens, a pair or ``(B, 2)`` per item.
        flash_falloff: k of the flash's 1/(1 + k r²) (:func:`flash_falloff_map`), a number or ``(B,)``.

    ``batch_shape`` is ``()`` for a stage shared by the batch, ``(B,)`` once any of them is per item;
    :meth:`to` moves it, indexing picks items, :meth:`stack` joins stages of one layout.

    Example:
        >>> two = LightStage.stack([LightStage.dome(), LightStage.dome(flash_falloff=0.3)])
        >>> two.batch_shape, tuple(two.flash_direction.shape), float(two[1].flash_falloff)
        ((2,), (2, 3), 0.3)
    """

    led_directions: Tensor
    solid_angle: float
    diameter: float = 1.58
    flash_offset: tuple[float, float] | Tensor = (0.05, 0.0)
    camera_distance: float = 1.0
    ideal_lambertian: bool = False
    flash_falloff: float | Tensor = 0.0

    def __post_init__(self):
        leds = self.led_directions
        if not isinstance(leds, Tensor) or leds.dim() not in (2, 3) or leds.shape[-1] != 3:
            raise ValueError(f"led_directions: expected a tensor (N, 3) or (B, N, 3), got "
                             f"{tuple(leds.shape) if isinstance(leds, Tensor) else type(leds).__name__}")
        offset = torch.as_tensor(self.flash_offset)
        if offset.shape[-1:] != (2,) or offset.dim() > 2:
            raise ValueError(f"flash_offset: expected (x, y) or (B, 2), got shape {tuple(offset.shape)}")
        sizes = {t.shape[0] for t in (leds[..., 0, 0], offset[..., 0], torch.as_tensor(self.flash_falloff))
                 if t.dim() == 1}
        if len(sizes) > 1:
            raise ValueError(f"LightStage: per-item led_directions, flash_offset and flash_falloff disagree "
                             f"on the batch size: {sorted(sizes)}")
        _check_falloff(self.flash_falloff, self.batch_shape)

    @classmethod
    def dome(cls, count: int = 40, subdivisions: int = 2, min_z: float = 0.0, **kwargs) -> "LightStage":
        """``count`` LEDs at vertices of a geodesic sphere on the camera-facing cap z ≥ ``min_z``,
        spread evenly by farthest-point selection from the vertex on the camera axis; each
        stands for an equal share of the cap's solid angle 2π(1 − min_z)."""
        verts = icosphere(subdivisions)
        cand = verts[verts[:, 2] >= min_z - 1e-9]
        if not 0 < count <= cand.shape[0]:
            raise ValueError(f"count: expected 1…{cand.shape[0]} vertices on the cap for {subdivisions} "
                             f"subdivisions, got {count}")
        chosen = [int(cand[:, 2].argmax())]
        dist = torch.linalg.vector_norm(cand - cand[chosen[0]], dim=1)
        for _ in range(count - 1):
            nxt = int(dist.argmax())
            chosen.append(nxt)
            dist = torch.minimum(dist, torch.linalg.vector_norm(cand - cand[nxt], dim=1))
        return cls(cand[chosen], 2 * math.pi * (1 - min_z) / count, **kwargs)

    @classmethod
    def ideal(cls, samples: int = 2000, **kwargs) -> "LightStage":
        """Continuous full-sphere gradients: exact closed form for Lambertian shading, a
        ``samples``-point quadrature for any other model."""
        return cls(fibonacci_sphere(samples), 4 * math.pi / samples, ideal_lambertian=True, **kwargs)

    @classmethod
    def stack(cls, stages: list["LightStage"]) -> "LightStage":
        """One stage per batch item ``(B,)`` from stages of one layout (LED count, solid angle,
        dome, camera distance and kind); each may be batched already."""
        if not stages or not all(isinstance(s, LightStage) for s in stages):
            raise TypeError("stages: expected a non-empty list of LightStage")
        first = stages[0]
        for s in stages[1:]:
            same = (s.led_directions.shape[-2], s.solid_angle, s.diameter, s.camera_distance, s.ideal_lambertian)
            if same != (first.led_directions.shape[-2], first.solid_angle, first.diameter, first.camera_distance,
                        first.ideal_lambertian):
                raise ValueError("stages: expected one layout (LED count, solid angle, diameter, camera distance, "
                                 "ideal_lambertian) for all")
        items = [s if s.batch_shape else s.expand(1) for s in stages]
        leds = torch.cat([s.led_directions for s in items])
        return dataclasses.replace(first, led_directions=leds,
                                   flash_offset=torch.cat([torch.as_tensor(s.flash_offset, dtype=leds.dtype,
                                                                           device=leds.device) for s in items]),
                                   flash_falloff=torch.cat([torch.as_tensor(s.flash_falloff, dtype=leds.dtype,
                                                                            device=leds.device) for s in items]))

    @property
    def batch_shape(self) -> tuple[int, ...]:
        for t in (self.led_directions[..., 0, 0], torch.as_tensor(self.flash_offset)[..., 0],
                  torch.as_tensor(self.flash_falloff)):
            if t.dim() == 1:
                return (t.shape[0],)
        return ()

    def expand(self, batch: int) -> "LightStage":
        """The same stage per item of a batch of ``batch`` (every property ``(B, …)``)."""
        if self.batch_shape not in ((), (batch,)):
            raise ValueError(f"batch: the stage already has batch_shape {self.batch_shape}, asked for {batch}")
        leds = self.led_directions
        like = dict(dtype=leds.dtype, device=leds.device)
        return dataclasses.replace(
            self, led_directions=leds.expand(batch, *leds.shape[-2:]),
            flash_offset=torch.as_tensor(self.flash_offset, **like).expand(batch, 2),
            flash_falloff=torch.as_tensor(self.flash_falloff, **like).expand(batch))

    def __getitem__(self, index) -> "LightStage":
        """Batch item(s) ``index`` (an int gives an unbatched stage)."""
        if not self.batch_shape:
            raise IndexError("LightStage: a stage shared by the batch has no items to index")
        full = self.expand(self.batch_shape[0])
        return dataclasses.replace(full, led_directions=full.led_directions[index],
                                   flash_offset=full.flash_offset[index], flash_falloff=full.flash_falloff[index])

    def to(self, device=None, dtype: torch.dtype | None = None) -> "LightStage":
        """A copy with every tensor on ``device`` and (floating) in ``dtype``."""
        def move(v):
            return v.to(device=device, dtype=dtype) if isinstance(v, Tensor) else v

        return dataclasses.replace(self, led_directions=move(self.led_directions),
                                   flash_offset=move(self.flash_offset), flash_falloff=move(self.flash_falloff))

    @property
    def flash_direction(self) -> Tensor:
        """Unit direction towards the flash ``(*batch_shape, 3)``."""
        leds = self.led_directions
        offset = torch.as_tensor(self.flash_offset, dtype=leds.dtype, device=leds.device)
        offset = offset.expand(*self.batch_shape, 2)
        v = torch.cat([offset, torch.full_like(offset[..., :1], self.camera_distance)], -1)
        return v / torch.linalg.vector_norm(v, dim=-1, keepdim=True)

    def falloff_map(self, height: int, width: int, dtype=torch.float64, device=None) -> Tensor:
        """The flash's fall-off ``(B or 1, 1, H, W)`` (:func:`flash_falloff_map`)."""
        return flash_falloff_map(height, width, self.flash_falloff, dtype, device)

    def pattern(self, name: str) -> Tensor:
        """Weights ``(*batch_shape, N)`` of the LEDs for a gradient pattern (conventions: Spherical gradient illumination)."""
        w = self.led_directions
        table = {"X": (1 + w[..., 0]) / 2, "Y": (1 + w[..., 1]) / 2, "Z": (1 + w[..., 2]) / 2,
                 "Xc": (1 - w[..., 0]) / 2, "Yc": (1 - w[..., 1]) / 2, "Zc": (1 - w[..., 2]) / 2,
                 "C": torch.ones_like(w[..., 0])}
        if name not in table:
            raise KeyError(f"pattern: expected one of {GRADIENTS}, got {name!r}")
        return table[name]
