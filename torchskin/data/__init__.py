"""Loaders for measured reflectance data."""
from . import curet

__all__ = ["curet"]
