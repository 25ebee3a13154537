"""Rendering a capture on the synthetic light stage (:mod:`~torchskin.capture.stage`): the spherical-gradient
frames, the cross- and co-polarized flash frames with their fall-off and color transform, an optional color
chart, and sensor noise (thesis ch. 4, conventions: Spherical gradient illumination).

Intensities are normalized so that the cross-polarized images carry the full
diffuse radiance and the co-polarized flash image adds the specular lobe to it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch
from torch import Tensor

from .._checks import check_finite, check_shape
from ..models import Lambertian, build_model
from ..models.base import ScatteringModel
from .color_chart import chart_labels, macbeth_reflectance
from .render_options import Flash, Materials, SensorNoise, check_noise
from .shading import channel_parameters, pixel_parameters, pixel_shading
from .stage import FRAMES, GRADIENTS, LightStage

__all__ = ["Capture", "sensor_noise", "render_capture"]

# truth entries that hold one slice per batch item, with their number of dimensions when they do
_PER_ITEM = {"normals": 4, "albedo": 4, "mask": 4, "regions": 3, "led_directions": 3, "flash_direction": 2,
             "flash_falloff": 1}


def _move(value, device, dtype):
    if isinstance(value, Tensor):
        return value.to(device=device, dtype=dtype if value.is_floating_point() else None)
    if isinstance(value, dict):
        return {k: _move(v, device, dtype) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return type(value)(_move(v, device, dtype) for v in value)
    if isinstance(value, LightStage):
        return value.to(device, dtype)
    return value


@dataclass
class Capture:
    """Rendered frames ``(B, ch, H, W)`` by name (see ``FRAMES``), the mask ``(B, 1, H, W)`` of
    the subject (in the frame of ``C``), the truth used, and per frame the ground-truth flow
    ``(B, 2, H, W)`` in the warp convention of :mod:`torchskin.align`: ``warp(frame, flow) ≈``
    the frame at rest, ``warp(img, flow)(x) = img(x + flow(x))`` (zero for a static capture;
    :func:`torchskin.capture.move_capture` moves one).

    Batched and device-movable: :meth:`to` moves every tensor (the truth's included), indexing
    picks batch items (``capture[1:]``, ``capture[[0, 2]]``; an int keeps a batch of one).
    """

    images: dict[str, Tensor]
    flow: dict[str, Tensor]
    mask: Tensor
    truth: dict = field(default_factory=dict)

    @property
    def batch_size(self) -> int:
        return self.mask.shape[0]

    def to(self, device=None, dtype: torch.dtype | None = None) -> "Capture":
        """A copy with every tensor on ``device`` and every floating one in ``dtype``."""
        return Capture(_move(self.images, device, dtype), _move(self.flow, device, dtype),
                       self.mask.to(device), _move(self.truth, device, dtype))

    def __getitem__(self, index) -> "Capture":
        index = [index] if isinstance(index, int) else index
        truth = {k: (v[index] if k in _PER_ITEM and isinstance(v, Tensor) and v.dim() == _PER_ITEM[k] else v)
                 for k, v in self.truth.items()}
        if isinstance(truth.get("stage"), LightStage) and truth["stage"].batch_shape:
            truth["stage"] = truth["stage"][index]
        return Capture({k: v[index] for k, v in self.images.items()}, {k: v[index] for k, v in self.flow.items()},
                       self.mask[index], truth)


def sensor_noise(images: dict[str, Tensor], read_noise: float, shot_noise: float,
                 generator: torch.Generator) -> dict[str, Tensor]:
    """Gaussian sensor noise σ² = read² + shot · I added to each frame (a new dict; inputs kept)."""
    check_noise(read_noise, shot_noise)
    if not (read_noise or shot_noise):
        return dict(images)
    out = {}
    for name, img in images.items():
        sigma = torch.sqrt(read_noise ** 2 + shot_noise * img.clamp_min(0))
        out[name] = img + sigma * torch.randn(img.shape, generator=generator, dtype=img.dtype).to(img.device)
    return out


def _per_item(values: Tensor) -> Tensor:
    """``()`` or ``(B,)`` → broadcastable against ``(B, ch, H, W)``."""
    return values.reshape(-1, 1, 1, 1)


def _closed_form_shade(name: str, normal_axis: Tensor) -> Tensor:
    """The full-sphere integrals (conventions: Spherical gradient illumination) for a white Lambertian surface: X = (1 + 2 n_x / 3)/2,
    X̂ = (1 − 2 n_x / 3)/2, C = 1, ``normal_axis`` the normal's component along the pattern's axis."""
    if name == "C":
        return torch.ones_like(normal_axis)
    sign = -1.0 if name.endswith("c") else 1.0
    return (1 + sign * 2 * normal_axis / 3) / 2


def _chart_frames(stage: LightStage, corner: str, H: int, W: int, channels: int, dtype, device
                  ) -> tuple[Tensor, dict, Tensor]:
    """A flat matte color chart facing the camera: its reflectance image ``(1, 3, H, W)``, its
    Lambertian shading per frame ``(*batch_shape)`` (before fall-off and color matrix) and its labels ``(H, W)``."""
    labels = chart_labels(H, W, corner).to(device)
    refl = macbeth_reflectance(dtype).to(device)
    if channels != 3:
        raise ValueError(f"checker: needs RGB albedo (3 channels), got {channels}")
    card = torch.full((3, H, W), 0.02, dtype=dtype, device=device)           # the chart's black surround
    on = labels >= 0
    card[:, on] = refl[labels[on]].T
    card = card * (labels != -1)
    leds = stage.led_directions
    lambert = leds[..., 2].clamp_min(0) / math.pi                          # (*batch, N): n = (0, 0, 1)
    shade = {}
    for name in GRADIENTS:
        if stage.ideal_lambertian:
            one = torch.zeros((), dtype=dtype, device=device)
            shade[name] = _closed_form_shade(name, one if name[0] != "Z" else one + 1)
        else:
            shade[name] = (lambert * stage.pattern(name) * stage.solid_angle).sum(-1)
    shade["flash"] = stage.flash_direction[..., 2].clamp_min(0) / math.pi
    return card[None], shade, labels


def _check_inputs(stage, normals: Tensor, albedo: Tensor, options: tuple) -> None:
    if not isinstance(stage, LightStage):
        raise TypeError(f"stage: expected a LightStage, got {type(stage).__name__}")
    for name, kind, given in zip(("materials", "flash", "noise"), (Materials, Flash, SensorNoise), options):
        if not isinstance(given, kind):
            raise TypeError(f"{name}: expected a {kind.__name__}, got {type(given).__name__}")
    check_shape(normals, "normals", ndim=4, last=(3, None, None))
    check_finite(normals, "normals")
    check_shape(albedo, "albedo", ndim=4)
    B, _, H, W = normals.shape
    if albedo.shape[0] != B or albedo.shape[-2:] != (H, W):
        raise ValueError(f"albedo: expected (B={B}, ch, {H}, {W}), got {tuple(albedo.shape)}")
    if stage.batch_shape not in ((), (B,)):
        raise ValueError(f"stage: batch_shape {stage.batch_shape} does not match the {B} subjects of normals")


@dataclass
class _Scene:
    """What every frame of one render shares: the masked pixels, their normals ``(P, 3)``, batch item
    ``(P,)`` and model parameters, and the stage on the normals' device and dtype."""

    stage: LightStage
    normals: Tensor
    albedo: Tensor
    mask: Tensor
    pixels: Tensor
    item: Tensor
    view: Tensor

    def image(self, per_pixel: Tensor) -> Tensor:
        """``(P,)`` values of the masked pixels → ``(B, 1, H, W)`` (zero elsewhere)."""
        B, _, H, W = self.normals.shape
        img = torch.zeros(B, H, W, dtype=per_pixel.dtype, device=per_pixel.device)
        img[self.mask[:, 0]] = per_pixel
        return img.unsqueeze(1)

    def shade(self, model, params, lights: Tensor) -> Tensor:
        """Radiance ``(P, N)`` under ``lights`` ``(N, 3)`` or per item ``(B, N, 3)``."""
        return pixel_shading(model, params, self.pixels, lights, self.view, self.item)


def _channels(shade: Tensor) -> list[Tensor]:
    """The shading ``(P, N)``, or one ``(P, N, C)`` per channel as C fresh ``(P, N)`` tensors, as a
    one-channel render has them (a BLAS sum can depend on where its matrix starts in memory)."""
    return [shade] if shade.dim() == 2 else [shade[..., c].contiguous() for c in range(shade.shape[-1])]


def _shaded(scene: _Scene, shades: list[Tensor], per_pixel) -> Tensor:
    """Albedo × ``per_pixel(shade)`` (``(P, N)`` → ``(P,)``) as an image ``(B, ch, H, W)``: one shading
    for every channel, or one per channel (:func:`_channels`)."""
    if len(shades) == 1:
        return scene.albedo * scene.image(per_pixel(shades[0]))
    return torch.cat([scene.albedo[:, c:c + 1] * scene.image(per_pixel(s)) for c, s in enumerate(shades)], 1)


def _gradient_frames(scene: _Scene, model, params, closed_form: bool) -> dict[str, Tensor]:
    stage, albedo, mask = scene.stage, scene.albedo, scene.mask
    if closed_form:
        return {name: albedo * _closed_form_shade(name, scene.normals[:, "XYZ".index(name[0]) if name != "C" else 2]
                                                  .unsqueeze(1)) * mask for name in GRADIENTS}
    shades = _channels(scene.shade(model, params, stage.led_directions))              # (P, N) each
    images = {}
    for name in GRADIENTS:
        w = stage.pattern(name) * stage.solid_angle                                   # (N,) or (B, N)
        images[name] = _shaded(scene, shades, lambda s: s @ w if w.dim() == 1 else (s * w[scene.item]).sum(-1))
    return images


def _flash_frames(scene: _Scene, model, params, specular, spec_params) -> tuple[Tensor, Tensor]:
    """Cross- and co-polarized flash frames before chart, fall-off, exposure and color transform."""
    flash = scene.stage.flash_direction.unsqueeze(-2)                                # (1, 3) or (B, 1, 3)
    cross = _shaded(scene, _channels(scene.shade(model, params, flash)), lambda s: s[:, 0])
    if specular is None:
        return cross, cross
    return cross, cross + scene.image(scene.shade(specular, spec_params, flash)[:, 0]) * scene.mask


def _add_chart(images: dict, cross: Tensor, co: Tensor, scene: _Scene, checker: str):
    B, ch, H, W = scene.albedo.shape
    card, card_shade, labels = _chart_frames(scene.stage, checker, H, W, ch, scene.albedo.dtype,
                                             scene.albedo.device)
    if bool((scene.mask[:, 0] & (labels != -1)).any()):
        raise ValueError(f"checker: the chart in the {checker} corner overlaps the mask; leave room for it")
    images = {name: img + card * _per_item(card_shade[name]) for name, img in images.items()}
    flash = card * _per_item(card_shade["flash"])
    return images, cross + flash, co + flash, labels


def _color_matrix(frames: tuple[Tensor, ...], flash_transform, lit: Tensor) -> tuple[Tensor, ...]:
    """Flash frames M·I + b over the lit pixels (the LED-to-flash color difference)."""
    like = frames[0]
    M, b = (torch.as_tensor(t, dtype=like.dtype, device=like.device) for t in flash_transform)
    if like.shape[1] != 3 or M.shape != (3, 3) or b.shape != (3,):
        raise ValueError("flash_transform: needs RGB images, a (3, 3) matrix and a (3,) offset")
    return tuple((torch.einsum("ij,bjhw->bihw", M, f) + b[None, :, None, None]) * lit for f in frames)


def _scene(stage: LightStage, normals: Tensor, albedo: Tensor, mask: Tensor | None) -> _Scene:
    dtype, dev = normals.dtype, normals.device
    if mask is None:
        mask = (torch.linalg.vector_norm(normals, dim=1, keepdim=True) > 0.5) & (normals[:, 2:3] > 0)
    mask = mask.to(dev).bool()
    on = mask[:, 0]
    item = torch.arange(normals.shape[0], device=dev)[:, None, None].expand_as(on)[on]
    return _Scene(stage.to(dev, dtype), normals, albedo, mask, normals.permute(0, 2, 3, 1)[on], item,
                  torch.tensor([0.0, 0.0, 1.0], dtype=dtype, device=dev))


def _per_channel(model, channels: int) -> list:
    """``[model]``, or the models of a list of one per channel (checked against albedo's ``channels``)."""
    models = list(model) if isinstance(model, (list, tuple)) else [model]
    if len(models) > 1 and len(models) != channels:
        raise ValueError(f"model: one model per channel needs {channels} models (albedo's channels), "
                         f"got {len(models)}")
    return models


def _truth_params(models: list) -> dict[str, Tensor]:
    """The models' physical parameters (one model's, or one per channel stacked on a last dim)."""
    per = [{k: v.detach() for k, v in m.physical().items()} for m in models]
    return per[0] if len(per) == 1 else {k: torch.stack([p[k] for p in per], -1) for k in per[0]}


@dataclass
class _Shading:
    """The materials as one render uses them: the diffuse models (one, or one per channel), their
    regions and per-pixel parameters, the specular model and its parameters, and whether the closed
    form of a white Lambertian surface under the ideal stage replaces the shading."""

    models: list
    regions: Tensor | None
    params: dict
    specular: ScatteringModel | None
    spec_params: dict | None
    closed_form: bool


def _shading(scene: _Scene, materials: Materials, *, differentiable: bool) -> _Shading:
    dtype, mask = scene.normals.dtype, scene.mask
    specular = materials.specular
    if isinstance(specular, str):
        specular = build_model(specular, dtype=dtype)
    model, regions = materials.model, materials.regions
    closed_form = model is None and scene.stage.ideal_lambertian
    if model is None:
        model, regions = Lambertian(albedo=1.0, dtype=dtype), None
    models = _per_channel(model, scene.albedo.shape[1])
    with torch.set_grad_enabled(differentiable and torch.is_grad_enabled()):
        params = channel_parameters(models, regions, mask) if len(models) > 1 else \
            pixel_parameters(models[0], regions, mask)
        spec_params = None if specular is None else pixel_parameters(specular, None, mask)
    return _Shading(models, regions, params, specular, spec_params, closed_form)


def _flash_light(scene: _Scene, frames: tuple[Tensor, Tensor], flash: Flash, labels: Tensor | None
                 ) -> tuple[Tensor, Tensor]:
    """The flash frames under the stage's fall-off, the flash's exposure and its color transform."""
    normals, mask = scene.normals, scene.mask
    gain = scene.stage.falloff_map(*normals.shape[-2:], normals.dtype, normals.device) * flash.exposure
    frames = tuple(f * gain for f in frames)
    if flash.transform is not None:
        frames = _color_matrix(frames, flash.transform, mask if labels is None else mask | (labels != -1))
    return frames


def _truth(scene: _Scene, shading: _Shading, flash: Flash, noise: SensorNoise, labels: Tensor | None) -> dict:
    stage, dtype, device = scene.stage, scene.normals.dtype, scene.normals.device
    return {"normals": scene.normals, "albedo": scene.albedo, "mask": scene.mask,
            "led_directions": stage.led_directions, "flash_direction": stage.flash_direction, "stage": stage,
            "params": _truth_params(shading.models), "regions": shading.regions, "specular": shading.specular,
            "flash_transform": flash.transform, "flash_falloff": stage.flash_falloff,
            "flash_exposure": flash.exposure, "read_noise": noise.read, "shot_noise": noise.shot,
            "seed": noise.seed, "checker": labels,
            "checker_reflectance": None if labels is None else macbeth_reflectance(dtype).to(device)}


def render_capture(stage: LightStage, normals: Tensor, albedo: Tensor, mask: Tensor | None = None, *,
                   materials: Materials = Materials(), flash: Flash = Flash(), noise: SensorNoise = SensorNoise(),
                   checker: str | None = None, differentiable: bool = False) -> Capture:
    """Render a static light-stage capture of ``B`` subjects.

    Motion is not rendered here: :func:`torchskin.capture.move_capture` moves a capture and
    records the ground-truth flows. For a moving, noisy capture render without noise and
    give the noise to ``move_capture``, so that the moved frames carry fresh, unwarped noise.

    Args:
        stage: shared by the batch, or per subject (``stage.batch_shape == (B,)``: its own LED
            directions, flash offset and fall-off each).
        normals: ``(B, 3, H, W)`` unit normals (camera frame).
        albedo: ``(B, ch, H, W)`` color that multiplies the model's shading.
        mask: ``(B, 1, H, W)``; default: pixels with a unit normal facing the camera.
        materials: the diffuse model (default Lambertian), its regions and the specular lobe
            (:class:`~torchskin.capture.render_options.Materials`).
        flash: the flash frames' color transform, fall-off and exposure
            (:class:`~torchskin.capture.render_options.Flash`).
        noise: the sensor noise (:class:`~torchskin.capture.render_options.SensorNoise`; default none).
        checker: a corner (``"top-left"``, ``"top-right"``, ``"bottom-left"``,
            ``"bottom-right"``) for a 24-patch color chart (:mod:`~torchskin.capture.color_chart`):
            a flat matte card facing the camera, lit by every pattern and by the flash (with its
            fall-off and color transform); it must not overlap the mask. Its patch labels
            ``(H, W)`` are ``truth["checker"]``, its reflectances ``truth["checker_reflectance"]``.
        differentiable: keep the autograd graph from the images to the raw parameters of the
            materials' models through their indexed evaluation (``model.physical(index=...)``:
            per region, per pixel, or global), so ``render_capture(...).images[name].sum().backward()``
            fills their ``.grad`` — only the elements that some masked pixel uses get a non-zero
            one. Off by default: the parameters are then evaluated under :func:`torch.no_grad` (as
            for data generation; the values are the same either way). When on, the shading is
            checkpointed per chunk, so memory stays bounded. Gradients with respect to
            ``normals``, ``albedo`` or a tensor ``flash.falloff`` flow either way.

    Returns:
        :class:`Capture` with zero flows; ``truth["stage"]`` is the stage used.
    """
    _check_inputs(stage, normals, albedo, (materials, flash, noise))
    if flash.falloff is not None:
        stage = replace(stage, flash_falloff=flash.falloff)
    scene = _scene(stage, normals, albedo, mask)
    shading = _shading(scene, materials, differentiable=differentiable)
    images = _gradient_frames(scene, shading.models[0], shading.params, shading.closed_form)
    cross, co = _flash_frames(scene, shading.models[0], shading.params, shading.specular, shading.spec_params)
    labels = None
    if checker is not None:
        images, cross, co, labels = _add_chart(images, cross, co, scene, checker)
    images["flash_cross"], images["flash_co"] = _flash_light(scene, (cross, co), flash, labels)
    images = sensor_noise(images, noise.read, noise.shot, torch.Generator().manual_seed(noise.seed))
    B, _, H, W = normals.shape
    flows = {name: torch.zeros(B, 2, H, W, dtype=normals.dtype, device=normals.device) for name in FRAMES}
    return Capture(images, flows, scene.mask, _truth(scene, shading, flash, noise, labels))
