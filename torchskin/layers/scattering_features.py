"""Per-curve physics parameters as a differentiable layer: a batched fit in the forward pass,
the implicit function theorem in the backward pass.

The forward pass solves θ*(y) = argmin_θ L(θ, y) for every curve with the fitting
engine (:meth:`torchskin.fitting.FitSettings.converge`, bounded Levenberg–Marquardt). At the optimum
∂L/∂θ = 0, so differentiating that identity gives

    dθ*/dy = −H⁻¹ ∂²L/∂θ∂y,     H = ∂²L/∂θ²  (the true Hessian, from autograd),

and a vector–Jacobian product needs one P×P solve per curve and one double
backward through L — no unrolling of the solver's iterations. A parameter that
rests on a bound of the fit (``FitResult.at_bound``) is held there by the bound,
not by ∂L/∂θ = 0: it gets zero gradient and the others are differentiated with
it held (the active set of the bounded problem). Fixed parameters, parameters a
normalization cannot see, and curves with too few points also get zero gradient.

The identity ∂L/∂θ = 0 holds only where the solve converged, so each curve is
solved to a tolerance (:func:`torchskin.fitting.converge.converge`: Levenberg–Marquardt,
then Newton's method and a projected valley search for the few still moving), with an
iteration cap that converging curves do not reach. A curve the cap stopped is flagged in the
:class:`CurveInfo` (``return_info=True``, or :attr:`ScatteringFeatures.last_info`),
counted in one warning per forward, and gets zero gradient. A curve without
signal (too few valid points, none positive) is flagged ``no_data`` and gets NaN
parameters, not the solver's start. Double backward is not supported.

Conditioning: (β, a, n) trade off against each other on retro-reflection curves
(:mod:`torchskin.fitting.converge`): the implicit gradient is exact, but the map y → θ* is
linear only over small steps with n free, and the solve takes more iterations. Fix n, as the
face study does (:meth:`ScatteringFeatures.for_study` holds the model's study values),
unless n itself is wanted.
"""
from __future__ import annotations

import math
import warnings

import torch
from torch import Tensor, nn

from .._checks import as_tensor
from ..fitting import CurveInfo, FitSettings
from ..measurements import Measurements
from ..models.registry import build_model, study_policy
from .arguments import check_curves
from .soft_curves import soft_angle_curves


def _measurements(radiance, theta_i, theta_s, phi_s, weight) -> Measurements:
    return Measurements(theta_i, theta_s, phi_s, radiance, weight)


def _unit_free(radiance: Tensor, weight, normalization: str) -> Tensor:
    """Each curve over its largest valid |value| where the fit does not depend on the curve's scale
    (``"scale"``, ``"max"``), so that the solver's tests see the same numbers in any unit."""
    if normalization == "none":
        return radiance
    ok = torch.isfinite(radiance) if weight is None else torch.isfinite(radiance) & (weight > 0)
    top = torch.where(ok, radiance.abs(), torch.zeros_like(radiance)).amax(-1, keepdim=True)
    return radiance / torch.where(top > 0, top, torch.ones_like(top))


class _ImplicitFit(torch.autograd.Function):
    """radiance, angles → fitted free parameters ``(*batch, P)`` (``space.names`` order) and bound flags."""

    @staticmethod
    def forward(ctx, settings: FitSettings, radiance, theta_i, theta_s, phi_s, weight):
        dtype = radiance.dtype
        args = [t.detach().to(torch.float64) for t in (radiance, theta_i, theta_s, phi_s)]
        w = None if weight is None else weight.detach().to(torch.float64)
        args[0] = _unit_free(args[0], w, settings.normalization)
        values, at_bound, info = settings.converge(_measurements(*args, w))
        # only converged curves satisfy ∂L/∂θ = 0, which the implicit gradient assumes
        held = at_bound | ~info.converged.unsqueeze(-1)
        ctx.settings, ctx.names = settings, settings.space().names
        ctx.save_for_backward(radiance, theta_i, theta_s, phi_s, weight, values, held)
        step = info.step.to(dtype)
        ctx.mark_non_differentiable(held, step)
        return values.to(dtype), held, info.converged, info.no_data, info.iterations, step

    @staticmethod
    def backward(ctx, grad_values, *_):
        if torch.is_grad_enabled():
            raise RuntimeError("ScatteringFeatures: double backward (create_graph=True through the fitted "
                               "parameters) is not supported: the implicit gradient is computed once")
        radiance, theta_i, theta_s, phi_s, weight, values, held = ctx.saved_tensors
        names, settings = ctx.names, ctx.settings
        wants = ctx.needs_input_grad[1:5]
        if not names or not any(wants):
            return (None,) * 6
        P = len(names)
        C = values[..., 0].numel()
        inputs = [t.detach().to(torch.float64).requires_grad_(w) for t, w in zip((radiance, theta_i, theta_s, phi_s), wants)]
        with torch.enable_grad():
            data = _measurements(*inputs, None if weight is None else weight.detach().to(torch.float64))
            obj = settings.objective(data)
            space = obj.space
            free = (~held.reshape(C, P)).to(torch.float64)
            mid = torch.tensor([sum(space.bounds[n]) / 2 for n in names], dtype=torch.float64, device=values.device)
            # NaN values (curves without data, all held) must not reach the graph
            values = values.detach().reshape(C, P)
            theta = torch.where(torch.isfinite(values), values, mid).requires_grad_(True)
            loss = obj.loss({n: theta[:, j:j + 1] for j, n in enumerate(names)}).sum()
            g = torch.autograd.grad(loss, theta, create_graph=True)[0]                  # (C, P)
            # the curves are independent, so row j of every curve's Hessian comes from one backward
            H = torch.stack([torch.autograd.grad(g[:, j].sum(), theta, retain_graph=True)[0] for j in range(P)], 1)
            H = H * free[:, :, None] * free[:, None, :] + torch.diag_embed(1.0 - free)
            v = torch.where(free > 0, grad_values.reshape(C, P).to(torch.float64), torch.zeros_like(free))
            u = _solve(H, v) * free                                                   # H⁻¹ v on the free set
            need = [t for t in inputs if t.requires_grad]
            grads = torch.autograd.grad(g, need, grad_outputs=-u, allow_unused=True)
        it = iter(grads)
        out = []
        for t, w in zip((radiance, theta_i, theta_s, phi_s), wants):
            gr = next(it) if w else None
            out.append(None if gr is None else gr.to(t.dtype))
        return (None, *out, None)


def _solve(H: Tensor, v: Tensor) -> Tensor:
    """H⁻¹ v per curve; a singular H (a direction the data do not determine) by its pseudo-inverse."""
    sol, info = torch.linalg.solve_ex(H, v.unsqueeze(-1))
    bad = (info != 0) | ~torch.isfinite(sol).all(-1).all(-1)
    if bool(bad.any()):
        sol = sol.clone()
        sol[bad] = torch.linalg.pinv(H[bad], hermitian=True) @ v[bad].unsqueeze(-1)
    return sol.squeeze(-1)


def _retro(theta_i: Tensor, theta_s, phi_s, like: Tensor):
    theta_i = as_tensor(theta_i, "theta_i", like=like)
    theta_s = theta_i if theta_s is None else as_tensor(theta_s, "theta_s", like=like)
    phi_s = torch.full_like(theta_i, math.pi) if phi_s is None else as_tensor(phi_s, "phi_s", like=like)
    return theta_i, theta_s, phi_s


def scattering_features(radiance: Tensor, theta_i, theta_s=None, phi_s=None, valid: Tensor | None = None, *,
                        settings: FitSettings | None = None, parameters: tuple[str, ...] | None = None,
                        return_info: bool = False):
    """Fitted physics parameters of every curve, differentiable in the radiance (and angles).

    Args:
        radiance: ``(*batch, K)`` curves, e.g. ``(B, R, C, K)`` subjects × regions × channels × bins.
        theta_i, theta_s, phi_s: Beckmann-frame angles broadcastable to ``radiance``; with
            ``theta_s``/``phi_s`` left out, the flash-beside-camera case θ_s = θ_i, φ_s = π (conventions: Angles and frames).
        valid: optional bool mask broadcastable to ``radiance`` (False points are ignored).
        settings: the inner fit (:class:`FitSettings`; default the absorptive Exponential model,
            ``"scale"`` normalization).
        parameters: output columns (default every fitted parameter, in the model's order);
            a derived parameter (a tied ``sub_slope``) repeats its source, a fixed one is constant.

        return_info: also return the :class:`CurveInfo` of every curve.

    Returns:
        ``(*batch, P)`` in the radiance's dtype (NaN for curves without signal), and the
        :class:`CurveInfo` with ``return_info``. Gradients: see the module docstring (zero
        for parameters at a bound and for curves that did not converge). One warning per
        call counts the curves the iteration cap stopped.

    Example:
        >>> theta = torch.linspace(0.0, 1.2, 20, dtype=torch.float64)
        >>> truth = build_model("oren-nayar", roughness=0.5, dtype=torch.float64)
        >>> y = truth(theta, theta, torch.full_like(theta, math.pi)).detach().expand(2, 20).clone()
        >>> p = scattering_features(y, theta, settings=FitSettings("oren-nayar", normalization="scale"))
        >>> p.shape, round(float(p[0, 0]), 4)
        (torch.Size([2, 2]), 0.5)
    """
    settings = settings or FitSettings()
    weight = check_curves(radiance, valid)
    theta_i, theta_s, phi_s = _retro(theta_i, theta_s, phi_s, radiance)
    # validate (shapes, ranges, NaN angles) before entering the autograd function
    _measurements(radiance.detach(), theta_i.detach(), theta_s.detach(), phi_s.detach(), weight)
    if radiance.shape[:-1].numel() == 0:
        out, info = _no_curves(radiance, output_names(settings, parameters))
        return (out, info) if return_info else out
    values, _, converged, empty, iterations, step = _ImplicitFit.apply(settings, radiance, theta_i, theta_s,
                                                                          phi_s, weight)
    info = CurveInfo(converged, empty, iterations, step)
    stopped = int((~converged & ~empty).sum())
    if stopped:
        warnings.warn(f"scattering_features: {stopped} of {converged.numel()} curves stopped at max_iter = "
                      f"{settings.max_iter} before converging; their parameters get zero gradient "
                      f"(see return_info)", RuntimeWarning, stacklevel=2)
    out = select_parameters(values, settings, parameters)
    return (out, info) if return_info else out


def _no_curves(radiance: Tensor, names: tuple[str, ...]) -> tuple[Tensor, CurveInfo]:
    """An empty batch's ``(*batch, P)`` parameters, on ``radiance``'s graph, and its :class:`CurveInfo`."""
    batch = radiance.shape[:-1]
    flags = torch.zeros(batch, dtype=torch.bool, device=radiance.device)
    step = torch.zeros(batch, dtype=radiance.dtype, device=radiance.device)
    out = (radiance.sum(-1, keepdim=True) * 0).expand(*batch, len(names))
    return out, CurveInfo(flags, flags, torch.zeros(batch, dtype=torch.long, device=radiance.device), step)


def output_names(settings: FitSettings, parameters=None) -> tuple[str, ...]:
    """The columns :func:`scattering_features` returns for ``parameters`` (checked against the model)."""
    space = settings.space()
    if parameters is None:
        return space.names
    probe = settings.probe()
    known = set(space.names) | set(space.fixed) | set(probe.tied())
    unknown = [p for p in parameters if p not in known]
    if unknown:
        raise ValueError(f"parameters: {unknown} are not parameters of {settings.model}; "
                         f"expected some of {sorted(known)}")
    return tuple(parameters)


def select_parameters(values: Tensor, settings: FitSettings, parameters=None) -> Tensor:
    """The fitted columns ``(*batch, P_fit)`` rearranged into ``parameters`` (see :func:`output_names`)."""
    space = settings.space(like=values)
    names = output_names(settings, parameters)
    if names == space.names:
        return values
    derived = settings.probe().tied()
    cols = []
    for n in names:
        source = derived.get(n, n)
        if source in space.names:
            cols.append(values[..., space.names.index(source)])
        else:
            v = torch.as_tensor(space.fixed[source], dtype=values.dtype, device=values.device)
            cols.append(torch.broadcast_to(v, values.shape[:-1]))
    return torch.stack(cols, -1)


class ScatteringFeatures(nn.Module):
    """:func:`scattering_features` as a module: curves ``(B, R, C, K)`` → parameters ``(B, R, C, P)``.

    Args:
        model: registry name of the scattering model fitted to every curve.
        parameters: output columns (default every fitted parameter); :attr:`names` lists them.
        normalization, method, bounds, fixed, starts, tie_slopes, seed: as in
            :func:`torchskin.fitting.fit` (defaults: ``"scale"`` normalization — conventions: Faces and age —,
            Levenberg–Marquardt from the model's defaults, so a curve's result does not depend on the rest of the batch).
        max_iter, tolerance: the solve of each curve stops when its step (in the unit box of
            the bounds) or the cosine between its gradient and its residuals falls below
            ``tolerance``, when its loss cannot resolve a better point, or when no step lowers it;
            ``max_iter`` is a cap that converging curves do not reach (:attr:`last_info` says which did).

    The inner solve has data-dependent control flow (active sets, early stopping),
    so it runs eagerly: under ``torch.compile`` it is excluded from the graph
    (``torch.compiler.disable``) and the layers around it compile.

    Example:
        >>> layer = ScatteringFeatures("absorptive-exponential", bounds={"slope": (0.01, 2.0)})
        >>> layer.names
        ('slope', 'beta', 'n', 'absorption')
    """

    def __init__(self, model: str = "absorptive-exponential", parameters: tuple[str, ...] | None = None, *,
                 normalization: str = "scale", method: str = "gradient", bounds: dict | None = None,
                 fixed: dict | None = None, starts: int = 1, max_iter: int = 200, tie_slopes: bool = True,
                 seed: int = 0, tolerance: float = 1e-9):
        super().__init__()
        self.settings = FitSettings(model, normalization, method, dict(bounds or {}), dict(fixed or {}),
                                    starts, max_iter, tie_slopes, seed, tolerance)
        self.last_info: CurveInfo | None = None
        self.settings.space()                     # fail early on unknown names or bad bounds
        self.parameters_out = None if parameters is None else tuple(parameters)
        self.names = output_names(self.settings, self.parameters_out)

    @classmethod
    def for_study(cls, model: str = "absorptive-exponential", **kwargs) -> "ScatteringFeatures":
        """The layer with the face study's settings of ``model``: the ranges and held values of its
        :func:`~torchskin.models.study_policy` (n held for the layered models), other arguments as for the constructor.

        Example:
            >>> ScatteringFeatures.for_study("absorptive-exponential").names
            ('slope', 'beta', 'absorption')
        """
        kwargs.setdefault("bounds", dict(study_policy(model).bounds))
        kwargs.setdefault("fixed", dict(study_policy(model).fixed))
        return cls(model, **kwargs)

    @torch.compiler.disable
    def forward(self, radiance: Tensor, theta_i, theta_s=None, phi_s=None, valid: Tensor | None = None, *,
                return_info: bool = False):
        """Parameters ``(B, R, C, P)`` (and the :class:`CurveInfo` with ``return_info``; the last
        forward's is also :attr:`last_info`)."""
        out, info = scattering_features(radiance, theta_i, theta_s, phi_s, valid, settings=self.settings,
                                        parameters=self.parameters_out, return_info=True)
        self.last_info = info
        return (out, info) if return_info else out

    def from_images(self, flash: Tensor, normals: Tensor, region_masks: Tensor, **binning) -> Tensor:
        """Parameters ``(B, R, C, P)`` straight from images, through :func:`soft_angle_curves`
        (differentiable in the flash image, the normals and soft region masks)."""
        curves = soft_angle_curves(flash, normals, region_masks, **binning)
        return self(curves.radiance, curves.theta, valid=curves.valid)

    def extra_repr(self) -> str:
        s = self.settings
        return f"model={s.model!r}, names={self.names}, normalization={s.normalization!r}, method={s.method!r}"
