"""The variational solver's options, its presets and its defaults by frame size."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from torchskin.geometry.warp import MODES

# Frames whose short side is below SMALL_FRAME px: their levels are cheap (the cost is per level,
# not per pixel) and the motion is large for the frame, so a finer pyramid (scale, coarsest short
# side) pays, and a blur of the frames before it keeps texture finer than its levels can hold
# (the scan lines of some Yale B frames, sensor noise) from aliasing into a false motion. From
# SMALL_FRAME up the dyadic pyramid keeps the cost down, and its coarser levels take a smoother
# flow, one more warp per level and no edge-aware weights. Measured in experiments/bench_align.py.
SMALL_FRAME = 256
BY_FRAME_SIZE = {"small": dict(scale=0.8, min_size=32, alpha=4.0, edge=0.1, warps=2, iterations=1, blur=0.7),
                 "large": dict(scale=0.5, min_size=24, alpha=6.0, edge=0.0, warps=3, iterations=2, blur=0.0)}


@dataclass(frozen=True)
class VariationalOptions:
    """Options of the ``"variational"`` method of :func:`~torchskin.align.optical_flow`. Those
    whose default is None are chosen by the frame's short side (``BY_FRAME_SIZE``: below
    ``SMALL_FRAME`` = 256 px the ``"small"`` values, otherwise the ``"large"`` ones).

    | option | default (small / large frame) | meaning | unit |
    |---|---|---|---|
    | ``alpha`` | 4 / 6 | smoothness weight | — |
    | ``alpha_size`` | 512 | frames whose short side is below it get ``alpha × side / alpha_size`` (None: off) | px |
    | ``gamma`` | 1 | gradient-constancy weight beside brightness constancy | — |
    | ``eps`` | 0.05 | Charbonnier ε of the data term | normalized intensity |
    | ``eps_smooth`` | 0.2 | Charbonnier ε of the smoothness term | px per px |
    | ``edge`` | 0.1 / 0 | edge-awareness: smoothness weighted by exp(−edge·\\|∇I_ref\\|) | 1 / normalized intensity |
    | ``warps`` | 2 / 3 | linearisations per level (for 512-px frames; ×√2 per halving of the frame on a dyadic pyramid) | count |
    | ``outer`` | 2 | lagged weight updates per warp | count |
    | ``iterations`` | 1 / 2 | SOR sweeps per update on a 512-px level (×2 per halving of the level) | count |
    | ``omega`` | 1.95 | SOR relaxation | — |
    | ``median`` | 5 | median filter of the flow after each level (1: off) | px (window side) |
    | ``scale`` | 0.8 / 0.5 | the pyramid's scale factor, in [0.3, 0.95] | — |
    | ``min_size`` | 32 / 24 | short side of the pyramid's coarsest level | px |
    | ``sigma`` | 4 | σ of the local contrast normalization of every level (removes smooth shading changes) | px |
    | ``normalize`` | True | whether that normalization runs | — |
    | ``floor`` | 0.5 | its contrast floor (keeps the noise of flat regions from being raised to texture) | fraction of the frame's contrast |
    | ``interpolation`` | ``"bilinear"`` | interpolation of the warp inside the solver, one of ``MODES`` | — |
    | ``blur`` | 0.7 / 0 | σ of a Gaussian blur of both frames before the pyramid (0: off) | px |
    """

    alpha: float | None = None
    alpha_size: float | None = 512
    gamma: float = 1.0
    eps: float = 0.05
    eps_smooth: float = 0.2
    edge: float | None = None
    warps: int | None = None
    outer: int = 2
    iterations: int | None = None
    omega: float = 1.95
    median: int = 5
    scale: float | None = None
    min_size: int | None = None
    sigma: float = 4.0
    normalize: bool = True
    floor: float = 0.5
    interpolation: str = "bilinear"
    blur: float | None = None

    def for_frame(self, H: int, W: int) -> VariationalOptions:
        """These options with their None ones set for an ``H × W`` frame from ``BY_FRAME_SIZE``."""
        auto = BY_FRAME_SIZE["small" if min(H, W) < SMALL_FRAME else "large"]
        return replace(self, **{k: v for k, v in auto.items() if getattr(self, k) is None})


VARIATIONAL_DEFAULTS = asdict(VariationalOptions())
# Frames under one lighting (the default) want contrast normalized over a wide window, with a floor
# so that flat skin's noise and JPEG blocks are not raised to texture, and a smooth flow; frames
# under two different lights want shading removed at a finer scale, gradient constancy weighted
# up and less smoothing. Their errors against DeepFlow, DIS and TV-L1 are on the results page
# (experiments/bench_align.py and experiments/bench_relit_yale.py write them). Frames lit by a gradient
# (a light stage's spherical gradients: bright on one side, dark on the other) want a lower contrast
# floor: the frame's contrast comes from its bright side, and the floor of frames under even light
# would silence the dark side's texture, which is faint but above the noise.
VARIATIONAL_PRESETS = {"same-light": {}, "relit": dict(sigma=2.0, gamma=2.0, alpha=3.0, floor=0.05, alpha_size=None,
                                                       edge=0.1, warps=2, iterations=2, omega=1.8, blur=0.0,
                                                       **{k: BY_FRAME_SIZE["large"][k] for k in ("scale", "min_size")}),
                       "gradient": dict(floor=0.25)}


def variational_options(options: dict, H: int, W: int) -> VariationalOptions:
    """The options of one ``H × W`` frame pair from the keyword options of
    :func:`~torchskin.align.optical_flow` (``preset`` and option names; options override the preset)."""
    options = dict(options)
    preset = options.pop("preset", "same-light")
    if preset not in VARIATIONAL_PRESETS:
        raise ValueError(f"preset: expected one of {sorted(VARIATIONAL_PRESETS)} for the variational method, "
                         f"got {preset!r}")
    names = [f.name for f in fields(VariationalOptions)]
    unknown = set(options) - set(names)
    if unknown:
        raise ValueError(f"options: unknown variational option(s) {sorted(unknown)}; "
                         f"expected some of {sorted(names)} or preset")
    opt = VariationalOptions(**{**VARIATIONAL_PRESETS[preset], **options}).for_frame(H, W)
    blur = opt.blur
    if isinstance(blur, bool) or not isinstance(blur, (int, float)) or not 0 <= blur < min(H, W):
        raise ValueError(f"blur: expected a Gaussian σ in px, 0 (off) ≤ σ < the frame's short side {min(H, W)}, "
                         f"got {blur!r}")
    if opt.interpolation not in MODES:
        raise ValueError(f"interpolation: expected one of {MODES}, got {opt.interpolation!r}")
    return opt
