"""Point sets on the unit sphere: a geodesic icosphere (the dome's LED positions) and a
Fibonacci spiral (a near-uniform quadrature for the ideal, continuous stage)."""
from __future__ import annotations

import math

import torch
from torch import Tensor


def icosphere(subdivisions: int = 2, dtype=torch.float64) -> Tensor:
    """Unit vertices ``(V, 3)`` of a geodesic sphere (12, 42, 162, 642… for 0, 1, 2, 3 subdivisions).

    Example:
        >>> v = icosphere(1)
        >>> tuple(v.shape), bool(torch.allclose(v.norm(dim=1), torch.ones(42, dtype=v.dtype)))
        ((42, 3), True)
    """
    if subdivisions < 0:
        raise ValueError(f"subdivisions: expected an integer ≥ 0, got {subdivisions}")
    t = (1 + math.sqrt(5)) / 2
    verts = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
             (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
             (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11),
             (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [tuple(c / math.sqrt(1 + t * t) for c in v) for v in verts]
    for _ in range(subdivisions):
        cache, new_faces = {}, []

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                p = [(x + y) / 2 for x, y in zip(verts[a], verts[b])]
                norm = math.sqrt(sum(c * c for c in p))
                verts.append(tuple(c / norm for c in p))
                cache[key] = len(verts) - 1
            return cache[key]

        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new_faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new_faces
    return torch.tensor(verts, dtype=dtype)


def fibonacci_sphere(count: int, dtype=torch.float64) -> Tensor:
    """``count`` nearly uniform unit directions ``(count, 3)`` over the whole sphere.

    Example:
        >>> p = fibonacci_sphere(500)
        >>> bool(p.mean(0).abs().max() < 1e-2)
        True
    """
    if count < 1:
        raise ValueError(f"count: expected at least 1 point, got {count}")
    i = torch.arange(count, dtype=dtype) + 0.5
    z = 1 - 2 * i / count
    r = torch.sqrt((1 - z * z).clamp_min(0))
    phi = math.pi * (3 - math.sqrt(5)) * i
    return torch.stack((r * torch.cos(phi), r * torch.sin(phi), z), -1)
