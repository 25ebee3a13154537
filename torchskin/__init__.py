"""torchskin: physics-based light-scattering models of skin, as differentiable PyTorch.

Subpackages load on first use (PEP 562): ``import torchskin`` alone imports none of them, so
``torchskin.models.build_model(...)`` pulls in torch and the models only, and OpenCV, Lightning,
scikit-learn and matplotlib load only with the subpackages that need them.
"""
import importlib as _importlib

__version__ = "0.2.0"

_SUBPACKAGES = ("optics", "geometry", "models", "fitting", "data", "capture", "align", "faces", "figures",
                "studies", "layers", "training", "sweep", "maps")

__all__ = ["__version__", *_SUBPACKAGES]


def __getattr__(name: str):
    if name in _SUBPACKAGES:
        return _importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_SUBPACKAGES})
