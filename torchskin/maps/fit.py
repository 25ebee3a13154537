"""``fit_maps``: a scattering model fitted to every pixel of a multi-light capture, chunk by chunk.

Every pixel's curve (:func:`~torchskin.maps.curves.pixel_curves`: its own angles per light) is fitted
by :func:`torchskin.fitting.fit` under ``"scale"`` normalization (one free scale per pixel, which
absorbs the albedo and the lights' common power), within the face study's ranges and held values by
default. The pixels go through in chunks of ``MapOptions.chunk``, here or as Ray tasks; a chunk's
result does not depend on where it ran.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm.auto import tqdm

from ..capture.light_capture import LightCapture
from ..fitting import fit
from ..fitting.api import METHODS
from ..fitting.arguments import check_count
from ..measurements import Measurements
from ..studies.age.fits import study_settings
from ..fitting.space import SearchSpace
from ..models import build_model
from .curves import REASONS, CurveOptions, capture_normals, pixel_curves, sample_weights
from .result import STATUS, ParameterMaps

BACKENDS = ("local", "ray")
PRIORS = (None, "pool")


@dataclass(frozen=True)
class MapOptions:
    """Settings of :func:`fit_maps`.

    Attributes:
        bounds: ``{parameter: (lo, hi)}`` replacing entries of the model's face-study ranges.
        fixed: ``{parameter: value}`` held instead of the model's study values (None: those, n = 1.37
            for the layered models).
        curves: how samples are chosen (:class:`~torchskin.maps.curves.CurveOptions`).
        chunk: pixels per chunk (the memory of a chunk's curves and fit grows with it, not with the
            capture).
        method, starts, random_starts, max_iter: as for :func:`torchskin.fitting.fit`.
        prior: None, or ``"pool"``: each map is replaced by its inverse-variance weighted mean over a
            disc of radius ``prior_radius`` pixels (:mod:`torchskin.maps.prior`).
        dtype: of the fit.
    """

    bounds: dict | None = None
    fixed: dict | None = None
    curves: CurveOptions = field(default_factory=CurveOptions)
    chunk: int = 4096
    method: str = "grid+gradient"
    starts: int = 2
    random_starts: int = 0
    max_iter: int = 30
    prior: str | None = None
    prior_radius: int = 2
    dtype: torch.dtype = torch.float64

    def __post_init__(self):
        check_count("chunk", self.chunk, 1, "a whole number of pixels")
        if self.method not in METHODS:
            raise ValueError(f"method: expected one of {METHODS}, got {self.method!r}")
        if self.prior not in PRIORS:
            raise ValueError(f"prior: expected None or 'pool', got {self.prior!r}")
        check_count("prior_radius", self.prior_radius, 1, "a whole number of pixels")


@dataclass(frozen=True)
class ChunkFit:
    """What fitting one chunk needs, picklable for a Ray task: the model's registry name, the
    options, their resolved bounds, held values and fitted parameters (:func:`resolve`), and the
    intra-op threads to fit with."""

    model: str
    options: MapOptions
    bounds: dict
    fixed: dict
    names: tuple[str, ...]
    threads: int

    def __call__(self, angles: tuple[torch.Tensor, ...], radiance: torch.Tensor, usable: torch.Tensor
                 ) -> dict[str, np.ndarray]:
        """Fit ``P`` curves (angles and radiance ``(P, N)``) → ``(P,)`` arrays: every free parameter,
        ``<name>_stderr``, ``delta_rms`` and ``status`` codes."""
        torch.set_num_threads(self.threads)
        o = self.options
        enough = usable.sum(1) >= o.curves.min_lights
        rows = enough.cpu().numpy()
        nan = np.full(rows.shape, np.nan)
        out = {"status": np.where(rows, 0, 1).astype(np.int8), "delta_rms": nan.copy(),
               **{k: nan.copy() for n in self.names for k in (n, f"{n}_stderr")}}
        if rows.any():
            take = [a[enough] for a in angles]
            weight = sample_weights(radiance[enough], usable[enough], o.curves.noise)
            data = Measurements(*take, radiance[enough], weight=weight)
            res = fit(self.model, data, normalization="scale", method=o.method, bounds=self.bounds,
                      fixed=self.fixed, starts=o.starts, random_starts=o.random_starts, max_iter=o.max_iter,
                      dtype=o.dtype)
            for name in self.names:
                out[name][rows] = res.params[name].detach().cpu().double().numpy()
                out[f"{name}_stderr"][rows] = res.stderr[name].detach().cpu().double().numpy()
            out["delta_rms"][rows] = res.delta_rms.detach().cpu().double().numpy()
            out["status"][rows] = np.where(res.status == "ok", 0, 1)
        return out


def resolve(model: str, options: MapOptions = MapOptions()) -> tuple[dict, dict, tuple[str, ...]]:
    """The bounds, held values and fitted parameters of ``model`` under ``options``: the face study's
    (:func:`torchskin.studies.age.fits.study_settings`) with ``options.bounds`` and ``options.fixed``.

    Raises:
        KeyError: a bound or held value of a parameter the model lacks.
        ValueError: a bound outside the model's range, a held value outside it.

    Example:
        >>> resolve("absorptive-exponential", MapOptions(fixed={"n": 1.4, "absorption": 0.0}))
        ({'slope': (0.01, 2.0), 'beta': (0.01, 1.0)}, {'n': 1.4, 'absorption': 0.0}, ('slope', 'beta'))
    """
    if not isinstance(model, str):
        raise TypeError(f"model: expected a registry name, got {type(model).__name__}")
    bounds, fixed = study_settings(model, options.bounds, options.fixed)
    space = SearchSpace.build(build_model(model), "scale", bounds, fixed, like=torch.zeros((), dtype=options.dtype))
    return bounds, fixed, tuple(space.names)


def fit_maps(capture: LightCapture, model: str, options: MapOptions = MapOptions(), *, backend: str = "local",
             address: str | None = None, workers: int | None = None, progress: bool = False) -> ParameterMaps:
    """Fit ``model`` (a registry name) to every pixel of ``capture``'s mask; returns its maps.

    Normals are the capture's own, else from photometric stereo on its frames
    (:func:`~torchskin.maps.curves.capture_normals`).

    Args:
        backend: ``"local"`` (the chunks one after another, here) or ``"ray"`` (each chunk a Ray task:
            a local Ray instance of ``workers`` CPUs by default, or the cluster at ``address``, e.g.
            ``"auto"`` or ``"ray://host:10001"``). Both give the same maps, bit for bit: a chunk is
            fitted by the same code, with the same starts and as many threads, wherever it runs.
        progress: a progress bar over the chunks (tqdm).

    Ctrl-C raises ``KeyboardInterrupt`` (a local Ray instance is shut down first).

    Example:
        >>> from torchskin.maps.synthetic import sphere_capture
        >>> cap, planted = sphere_capture(size=12, lights=20, noise=0.0)
        >>> maps = fit_maps(cap, "absorptive-exponential")
        >>> maps.names, maps.status_counts()["ok"] > 0
        (('slope', 'beta', 'absorption'), True)
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
    bounds, fixed, names = resolve(model, options)
    started = time.perf_counter()
    normals, usable_normal = capture_normals(capture)
    pixels = torch.nonzero((capture.mask & usable_normal).flatten()).flatten()
    chunks = [pixels[i:i + options.chunk] for i in range(0, pixels.numel(), options.chunk)]
    worker = ChunkFit(model, options, bounds, fixed, names, torch.get_num_threads())
    counts = dict.fromkeys(("total", "usable", *REASONS), 0)

    def curves_of(chunk):
        curves = pixel_curves(capture, normals, chunk, options.curves, options.dtype)
        for k, v in curves.counts().items():
            counts[k] += v
        return (curves.theta_i, curves.theta_s, curves.phi_s), curves.radiance, curves.usable

    with tqdm(total=pixels.numel(), disable=not progress, desc="fit-maps", unit="px", leave=False) as bar:
        if backend == "ray":
            from .ray_chunks import fit_on_ray

            parts = fit_on_ray(worker, chunks, curves_of, bar, address=address, workers=workers)
        else:
            parts = []
            for chunk in chunks:
                parts.append(worker(*curves_of(chunk)))
                bar.update(chunk.numel())
    maps = _assemble(model, names, capture, normals, usable_normal, pixels, parts, counts)
    if options.prior == "pool":
        from .prior import pool_maps

        maps = pool_maps(maps, options.prior_radius)
    maps.seconds = time.perf_counter() - started
    return maps


def _assemble(model, names, capture, normals, usable_normal, pixels, parts, counts) -> ParameterMaps:
    H, W = capture.size
    status = np.full(H * W, STATUS.index("masked"), dtype=np.int8)
    status[capture.mask.flatten().cpu().numpy()] = STATUS.index("no_data")
    flat = {k: np.full(H * W, np.nan) for k in [*names, *(f"{n}_stderr" for n in names), "delta_rms"]}
    idx = pixels.cpu().numpy()
    start = 0
    for part in parts:
        rows = idx[start:start + part["status"].size]
        status[rows] = part["status"]
        for k in flat:
            flat[k][rows] = part[k]
        start += part["status"].size
    shaped = {k: v.reshape(H, W) for k, v in flat.items()}
    n = (normals * usable_normal).permute(1, 2, 0).double().cpu().numpy()
    return ParameterMaps(model, {k: shaped[k] for k in names}, {k: shaped[f"{k}_stderr"] for k in names},
                         shaped["delta_rms"], status.reshape(H, W), n, capture.mask.cpu().numpy().copy(), counts)

