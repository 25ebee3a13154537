"""Scattering models: pure functions, and thin batched modules around them."""
from .base import ScatteringModel
from .directions import Directions
from .jensen import JensenDiffuse, jensen_radiance
from .lambertian import Lambertian, lambertian_radiance
from .oren_nayar import OrenNayar, oren_nayar_radiance
from .parameters import ParameterSpec
from .ragheb_hancock import (AbsorptiveRaghebHancock, RaghebHancock, absorptive_radiance, layered_terms,
                             ragheb_hancock_radiance)
from .specular import BeckmannSpecular, beckmann_specular_radiance
from .registry import (MODEL_LABELS, THESIS_MODELS, StudyPolicy, available_models, build_model, register_model,
                       roughness_name, study_policy)

__all__ = [
    "ScatteringModel", "ParameterSpec", "Directions", "build_model", "register_model", "available_models", "THESIS_MODELS", "MODEL_LABELS",
    "roughness_name", "StudyPolicy", "study_policy",
    "Lambertian", "OrenNayar", "JensenDiffuse", "RaghebHancock", "AbsorptiveRaghebHancock",
    "lambertian_radiance", "oren_nayar_radiance", "jensen_radiance", "ragheb_hancock_radiance",
    "absorptive_radiance", "layered_terms", "BeckmannSpecular", "beckmann_specular_radiance",
]
