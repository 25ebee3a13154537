"""Models by name (Mitsuba-style plugins): ``build_model("rh-gaussian", batch_shape=...)``."""
from __future__ import annotations

from typing import Callable

import torch

from .base import ScatteringModel
from .jensen import JensenDiffuse
from .lambertian import Lambertian
from .oren_nayar import OrenNayar
from .ragheb_hancock import AbsorptiveRaghebHancock, RaghebHancock
from .specular import BeckmannSpecular

_REGISTRY: dict[str, Callable[..., ScatteringModel]] = {}


def register_model(name: str, factory: Callable[..., ScatteringModel]) -> None:
    """Add a model factory under ``name`` (refuses to overwrite an existing name)."""
    if name in _REGISTRY:
        raise ValueError(f"model {name!r} is already registered")
    _REGISTRY[name] = factory


def available_models() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def build_model(name: str, batch_shape=(), **kwargs) -> ScatteringModel:
    """Instantiate a registered model; ``build_model(**model.config())`` rebuilds ``model``.

    Example:
        >>> build_model("rh-gaussian", batch_shape=(61, 1)).batch_shape
        torch.Size([61, 1])
    """
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown model {name!r}; available: {', '.join(_REGISTRY)}") from None
    dtype = kwargs.get("dtype")
    if dtype is not None and not (isinstance(dtype, torch.dtype) and dtype.is_floating_point):
        raise TypeError(f"dtype: expected a floating torch dtype such as torch.float32 or torch.float64, got {dtype!r}")
    return factory(batch_shape=batch_shape, **kwargs)


def roughness_name(model_name: str) -> str:
    """The parameter the face study calls the roughness of model ``model_name``
    (:attr:`ScatteringModel.roughness_parameter`; the thesis's σ/T, m and σ_s, §5.4).

    Raises:
        ValueError: the model has no roughness parameter (e.g. ``"lambertian"``).

    Example:
        >>> roughness_name("absorptive-exponential"), roughness_name("oren-nayar"), roughness_name("jensen")
        ('slope', 'roughness', 'sigma_s')
    """
    name = build_model(model_name).roughness_parameter
    if name is None:
        raise ValueError(f"model_name: {model_name!r} has no roughness parameter; expected a model with one, "
                         f"e.g. {', '.join(m for m in THESIS_MODELS if m != 'lambertian')}")
    return name


def _layered(cls: type[RaghebHancock], variant: str) -> Callable[..., ScatteringModel]:
    # the name fixes the correlation; a config may repeat it (model.config() does) but not contradict it
    name = f"{'rh' if cls is RaghebHancock else 'absorptive'}-{variant}"

    def factory(batch_shape=(), *, correlation: str = variant, **kwargs) -> ScatteringModel:
        if correlation != variant:
            raise ValueError(f"correlation: {name!r} is the {variant!r} variant, got {correlation!r}")
        return cls(variant, batch_shape, **kwargs)

    return factory


for _name, _factory in {
    "lambertian": Lambertian,
    "oren-nayar": OrenNayar,
    "jensen": JensenDiffuse,
    "rh-gaussian": _layered(RaghebHancock, "gaussian"),
    "rh-exponential": _layered(RaghebHancock, "exponential"),
    "absorptive-gaussian": _layered(AbsorptiveRaghebHancock, "gaussian"),
    "absorptive-exponential": _layered(AbsorptiveRaghebHancock, "exponential"),
    "beckmann-specular": BeckmannSpecular,
}.items():
    register_model(_name, _factory)

# the seven models the thesis compares (ch. 3 and ch. 5), in its order, with the short labels
# its tables use; the CUReT comparison and the age study both report under these
THESIS_MODELS = ("absorptive-exponential", "absorptive-gaussian", "rh-exponential", "rh-gaussian", "jensen",
                 "oren-nayar", "lambertian")
MODEL_LABELS = {"absorptive-exponential": "New Exp", "absorptive-gaussian": "New Gauss",
                "rh-exponential": "R–H Exp", "rh-gaussian": "R–H Gauss", "jensen": "Jensen",
                "oren-nayar": "Oren–Nayar", "lambertian": "Lambert", "beckmann-specular": "Beckmann specular"}
