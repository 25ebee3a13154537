"""Loaders for measured reflectance data: CUReT, UTIA and MERL."""
from . import curet, merl, utia

__all__ = ["curet", "merl", "utia"]
