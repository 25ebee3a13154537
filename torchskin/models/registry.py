"""Models by name (Mitsuba-style plugins): ``build_model("rh-gaussian", batch_shape=...)``."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Callable, Mapping

import torch

from .base import ScatteringModel
from .jensen import JensenDiffuse
from .lambertian import Lambertian
from .oren_nayar import OrenNayar
from .ragheb_hancock import AbsorptiveRaghebHancock, RaghebHancock
from .specular import BeckmannSpecular

_REGISTRY: dict[str, Callable[..., ScatteringModel]] = {}
_POLICIES: dict[str, "StudyPolicy"] = {}


@dataclass(frozen=True)
class StudyPolicy:
    """What a model means to the face study (thesis ch. 5, §5.2; conventions: Faces and age).

    Attributes:
        roughness: the parameter the study calls the model's roughness (None: it has none).
        bounds: ``{parameter: (lo, hi)}``, the ranges the study's fits search (the others keep
            the fit's defaults); read-only.
        fixed: ``{parameter: value}``, the values the study holds; read-only.
        nested: the registry name of the model this one contains (its fit starts the study's fit
            of this one), or None.
    """

    roughness: str | None = None
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    fixed: Mapping[str, float] = field(default_factory=dict)
    nested: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "bounds", MappingProxyType(dict(self.bounds)))
        object.__setattr__(self, "fixed", MappingProxyType(dict(self.fixed)))

    def check(self, name: str, specs) -> None:
        """Refuse (ValueError naming ``name`` and the entry) a roughness, range or held value that is
        not a parameter of ``specs`` within its bounds."""
        names = {s.name: s for s in specs}
        if self.roughness is not None and self.roughness not in names:
            raise ValueError(f"{name}: roughness: {self.roughness!r} is not one of {sorted(names)}")
        for attr, entries in (("bounds", self.bounds), ("fixed", self.fixed)):
            for k, v in entries.items():
                spec = names.get(k)
                lo, hi = v if attr == "bounds" else (v, v)
                if spec is None or not spec.lower <= lo <= hi <= spec.upper:
                    raise ValueError(f"{name}: study {attr}[{k!r}]: expected a parameter of the model within "
                                     f"its bounds, got {v!r}")


def register_model(name: str, factory: Callable[..., ScatteringModel], study: StudyPolicy | None = None) -> None:
    """Add a model factory under ``name`` (refuses to overwrite an existing name), with its face-study
    policy ``study`` (None: no roughness, ranges or held values), checked against the model's specs."""
    if name in _REGISTRY:
        raise ValueError(f"model {name!r} is already registered")
    study = study or StudyPolicy()
    if study != StudyPolicy():
        study.check(name, getattr(factory, "specs", None) or factory().specs)
    _REGISTRY[name] = factory
    _POLICIES[name] = study


def study_policy(name: str) -> StudyPolicy:
    """The face-study policy of registry model ``name``; no module is built.

    Raises:
        KeyError: an unknown model (with the registry's list).

    Example:
        >>> p = study_policy("absorptive-exponential")
        >>> p.roughness, dict(p.bounds)["slope"], dict(p.fixed), p.nested
        ('slope', (0.01, 2.0), {'n': 1.37}, 'rh-exponential')
    """
    try:
        return _POLICIES[name]
    except KeyError:
        raise KeyError(f"unknown model {name!r}; available: {', '.join(_REGISTRY)}") from None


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
    (:attr:`StudyPolicy.roughness`; the thesis's σ/T, m and σ_s, §5.4).

    Raises:
        ValueError: the model has no roughness parameter (e.g. ``"lambertian"``).

    Example:
        >>> roughness_name("absorptive-exponential"), roughness_name("oren-nayar"), roughness_name("jensen")
        ('slope', 'roughness', 'sigma_s')
    """
    name = study_policy(model_name).roughness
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

    factory.specs = cls.specs
    return factory


# The face study holds n: the flash curves barely constrain it, and the thesis leaves it out of the
# parameter–age test (§4.3.2, §6). Its value is R–H's for skin [81], the one the thesis quotes for
# these models (Figures 3.6–3.10).
_HELD_N = {"n": 1.37}
# thesis §5.2's ranges: R–H s ∈ [0.01, 4], the new model's s ∈ [0.01, 2], β ∈ [0.01, 1], a ∈ [0, 1],
# Oren–Nayar σ ∈ [0°, 180°], ρ ∈ [0, 1]; Jensen's σ_s, σ_a ∈ (0, 1) are its class bounds already
_RH_BOUNDS = {"slope": (0.01, 4.0), "beta": (0.01, 1.0)}
_ABSORPTIVE_BOUNDS = {"slope": (0.01, 2.0), "beta": (0.01, 1.0), "absorption": (0.0, 1.0)}

for _name, _factory, _study in (
    ("lambertian", Lambertian, None),
    ("oren-nayar", OrenNayar, StudyPolicy("roughness", {"roughness": (0.0, math.pi), "albedo": (0.0, 1.0)})),
    ("jensen", JensenDiffuse, StudyPolicy("sigma_s")),
    ("rh-gaussian", _layered(RaghebHancock, "gaussian"), StudyPolicy("slope", _RH_BOUNDS, _HELD_N)),
    ("rh-exponential", _layered(RaghebHancock, "exponential"), StudyPolicy("slope", _RH_BOUNDS, _HELD_N)),
    ("absorptive-gaussian", _layered(AbsorptiveRaghebHancock, "gaussian"),
     StudyPolicy("slope", _ABSORPTIVE_BOUNDS, _HELD_N, nested="rh-gaussian")),
    ("absorptive-exponential", _layered(AbsorptiveRaghebHancock, "exponential"),
     StudyPolicy("slope", _ABSORPTIVE_BOUNDS, _HELD_N, nested="rh-exponential")),
    ("beckmann-specular", BeckmannSpecular, StudyPolicy("roughness")),
):
    register_model(_name, _factory, _study)

# the seven models the thesis compares (ch. 3 and ch. 5), in the order of its chapter 5 tables
# (Oren–Nayar before Jensen), with the short labels its tables use; the CUReT comparison and the
# age study both report under these
THESIS_MODELS = ("absorptive-exponential", "absorptive-gaussian", "rh-exponential", "rh-gaussian", "oren-nayar",
                 "jensen", "lambertian")
MODEL_LABELS = {"absorptive-exponential": "New Exp", "absorptive-gaussian": "New Gauss",
                "rh-exponential": "R–H Exp", "rh-gaussian": "R–H Gauss", "jensen": "Jensen",
                "oren-nayar": "Oren–Nayar", "lambertian": "Lambert", "beckmann-specular": "Beckmann specular"}
