"""Per-curve physics parameters as a differentiable layer: a batched fit in the forward pass,
the implicit function theorem in the backward pass.

The forward pass solves θ*(y) = argmin_θ L(θ, y) for every curve with the fitting
engine (:func:`torchskin.fitting.fit`, bounded Levenberg–Marquardt). At the optimum
∂L/∂θ = 0, so differentiating that identity gives

    dθ*/dy = −H⁻¹ ∂²L/∂θ∂y,     H = ∂²L/∂θ²  (the true Hessian, from autograd),

and a vector–Jacobian product needs one P×P solve per curve and one double
backward through L — no unrolling of the solver's iterations. A parameter that
rests on a bound of the fit (``FitResult.at_bound``) is held there by the bound,
not by ∂L/∂θ = 0: it gets zero gradient and the others are differentiated with
it held (the active set of the bounded problem). Fixed parameters, parameters a
normalization cannot see, and curves with too few points also get zero gradient.

The identity ∂L/∂θ = 0 holds only where the solve converged, so each curve is
solved to a tolerance on its step and its gradient, or until the loss cannot resolve
a better point (a step's actual and predicted relative reductions both below
:data:`~torchskin.fitting.levenberg_marquardt.LOSS_RESOLUTION`: the forward-difference
gradient is at its noise floor), with an iteration cap that converging curves do not
reach. Levenberg–Marquardt takes every curve for up to ``NEWTON_AFTER`` iterations; the
few still moving then take Newton's steps with the exact Hessian (:mod:`.newton`:
Gauss–Newton converges only linearly along the flat directions of noisy curves), and
those that are not near a minimum yet go on with Levenberg–Marquardt with β and the
scale solved in closed form (:mod:`.projection`), until the cap. A curve the cap stopped is flagged in the
:class:`CurveInfo` (``return_info=True``, or :attr:`ScatteringFeatures.last_info`),
counted in one warning per forward, and gets zero gradient. A curve without
signal (too few valid points, none positive) is flagged ``no_data`` and gets NaN
parameters, not the solver's start. Double backward is not supported.

Conditioning: (β, a, n) trade off against each other on retro-reflection curves:
the Gauss–Newton matrix JᵀJ at the optimum is ill-conditioned with n free, and about
a hundred times better with n fixed (the measurement is on the results page, "The
scattering layer"). The implicit gradient is exact, but the map y → θ* is linear only
over small steps with n free, and the solve takes more iterations. Fix n, as the
face study does (:meth:`ScatteringFeatures.for_study` holds the model's study values),
unless n itself is wanted.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor, nn

from .._checks import as_tensor
from ..fitting import fit
from ..fitting.coverage import no_signal
from ..fitting.levenberg_marquardt import LOSS_RESOLUTION, minimize, to_x, to_z
from ..fitting.objective import Objective
from ..fitting.space import COARSE_GRID, SearchSpace
from ..measurements import Measurements
from ..models.registry import build_model, study_policy
from .arguments import check_curves, check_settings
from .newton import newton_polish
from .projection import LINEAR, ProjectedObjective, projectable
from .soft_curves import soft_angle_curves


# Levenberg–Marquardt iterations before the curves still moving switch to Newton's method (.newton)
NEWTON_AFTER = 60
# Newton iterations a curve gets: from near its optimum it converges in 1–3; one that does not is
# crawling along a valley and goes back to Levenberg–Marquardt
NEWTON_ITER = 6


@dataclass(frozen=True)
class FitSettings:
    """What the inner solve fits and how (everything :func:`torchskin.fitting.fit` takes)."""

    model: str = "absorptive-exponential"
    normalization: str = "scale"
    method: str = "gradient"
    bounds: dict = field(default_factory=dict)
    fixed: dict = field(default_factory=dict)
    starts: int = 1
    max_iter: int = 200
    tie_slopes: bool = True
    seed: int = 0
    tolerance: float = 1e-9

    def __post_init__(self):
        check_settings(self)

    def model_kwargs(self) -> dict:
        """Constructor options of the model (``tie_slopes`` for the layered models)."""
        return {"tie_slopes": self.tie_slopes} if hasattr(build_model(self.model), "tie_slopes") else {}

    def probe(self):
        return build_model(self.model, **self.model_kwargs())

    def space(self, like: Tensor | None = None) -> SearchSpace:
        return SearchSpace.build(self.probe(), self.normalization, self.bounds or None, self.fixed or None, like=like)

    def converge(self, data: Measurements) -> tuple[Tensor, CurveInfo]:
        """The free parameters ``(*batch, P)`` of every curve, solved to :attr:`tolerance`, and their
        :class:`CurveInfo`; curves without signal (:func:`no_signal`) get NaN."""
        model = build_model(self.model, batch_shape=data.batch_shape, dtype=torch.float64,
                            device=data.radiance.device, **self.model_kwargs())
        space = self.space(like=data.radiance)
        obj = Objective(model, data, space, self.normalization, torch.float64)
        empty = no_signal(obj, len(space.names))
        # no ftol (a loss change that small passes on noisy curves while the parameters still move),
        # only the test that the change is below the loss's rounding
        first = min(self.max_iter, NEWTON_AFTER)
        sol = minimize(obj, self._starts(obj, model, data), max_iter=first, ftol=0.0,
                       xtol=self.tolerance, gtol=self.tolerance, rtol=LOSS_RESOLUTION)
        if sol.interrupted:
            raise KeyboardInterrupt
        best = torch.nan_to_num(sol.sse, nan=torch.inf).argmin(1)
        rows = torch.arange(obj.C, device=best.device)
        state = [sol.z[rows, best], sol.converged[rows, best] & ~empty, sol.iterations[rows, best].clone(),
                 sol.step[rows, best]]
        if space.names and self.max_iter > first:
            newton = min(NEWTON_ITER, self.max_iter - first)
            self._continue(obj, state, empty, lambda sub, z: newton_polish(sub, z, newton, self.tolerance))
            self._continue(obj, state, empty, lambda sub, z: self._valley(sub, z, self.max_iter - first - newton))
        z, converged, iterations, step = state
        x = to_x(obj, z)
        values = torch.stack([x[n] for n in space.names], -1) if space.names else z
        values = torch.where(empty.unsqueeze(-1), torch.full_like(values, torch.nan), values)
        at_bound = ((z <= 1e-6) | (z >= 1 - 1e-6)) & ~empty.unsqueeze(-1)
        batch = tuple(data.batch_shape)
        info = CurveInfo(converged=converged.reshape(batch), no_data=empty.reshape(batch),
                         iterations=iterations.reshape(batch), step=step.reshape(batch))
        return values.reshape(*batch, -1), at_bound.reshape(*batch, -1), info

    @staticmethod
    def _continue(obj: Objective, state: list, empty: Tensor, solve) -> None:
        """Run ``solve(objective, z) → (z, converged, iterations, last step)`` on the curves of ``state``
        (z, converged, iterations, step) not converged yet, and update it in place."""
        z, converged, iterations, step = state
        left = (~converged & ~empty).nonzero().squeeze(-1)
        if left.numel() == 0:
            return
        zn, cn, taken, last = solve(obj.subset(left), z[left])
        z, converged, step = z.clone(), converged.clone(), step.clone()
        z[left], converged[left] = zn, cn
        iterations[left] += taken
        step[left] = torch.where(torch.isnan(last), step[left], last)
        state[:] = [z, converged, iterations, step]

    def _valley(self, obj: Objective, z: Tensor, budget: int):
        """Levenberg–Marquardt from ``z`` for ``budget`` iterations, for the curves Newton's method left
        unconverged: curves crawling along the β–a valley. Where the model allows it, β and the scale
        are solved in closed form at every point (:class:`.projection.ProjectedObjective`), which
        removes the valley from the search."""
        if budget <= 0:
            return z, torch.zeros_like(z[:, 0], dtype=torch.bool), torch.zeros_like(z[:, 0], dtype=torch.long), \
                torch.full_like(z[:, 0], torch.nan)
        projected = projectable(obj)
        solver = ProjectedObjective(obj) if projected else obj
        keep = [j for j, n in enumerate(obj.space.names) if n in solver.space.names]
        sol = minimize(solver, z[:, keep].unsqueeze(1), max_iter=budget, ftol=0.0,
                       xtol=self.tolerance, gtol=self.tolerance, rtol=LOSS_RESOLUTION)
        if sol.interrupted:
            raise KeyboardInterrupt
        out = z.clone()
        out[:, keep] = sol.z[:, 0]
        if projected:
            beta = solver.beta(to_x(solver, sol.z), build_model(self.model).spec(LINEAR).default)[:, 0]
            lo, hi = obj.space.bounds[LINEAR]
            out[:, obj.space.names.index(LINEAR)] = (beta - lo) / (hi - lo)
        return out, sol.converged[:, 0], sol.iterations[:, 0], sol.step[:, 0]

    def _starts(self, obj: Objective, model, data: Measurements) -> Tensor:
        """``(C, S, P)`` unit-box starts: the model's defaults and seeded random points (``"gradient"``), or
        the best point of a coarse grid (the grid methods)."""
        names = obj.space.names
        if self.method != "gradient" and names:
            res = fit(self.model, data, normalization=self.normalization, method="grid", bounds=self.bounds or None,
                      fixed=self.fixed or None, tie_slopes=self.tie_slopes, grid=self._coarse(names),
                      dtype=torch.float64)
            values = torch.stack([res.params[n].reshape(-1) for n in names], -1)
            return to_z(obj, torch.nan_to_num(values)).unsqueeze(1)
        g = torch.Generator(device="cpu").manual_seed(self.seed)
        z0 = torch.rand((obj.C, self.starts, len(names)), generator=g, dtype=torch.float64)
        z0[:, 0] = to_z(obj, torch.tensor([model.spec(n).default for n in names], dtype=torch.float64))
        return z0.to(obj.device)

    @staticmethod
    def _coarse(names) -> dict:
        return {n: COARSE_GRID.get(n, 11) for n in names}

    def solve(self, data: Measurements):
        """The fit of every curve; a Ctrl-C (or SIGTERM) inside it is raised again, not returned
        as half-finished parameters."""
        res = fit(self.model, data, normalization=self.normalization, method=self.method,
                  bounds=self.bounds or None, fixed=self.fixed or None, starts=self.starts,
                  max_iter=self.max_iter, seed=self.seed, tie_slopes=self.tie_slopes,
                  random_starts=0, dtype=torch.float64)
        if res.interrupted:
            raise KeyboardInterrupt
        return res


@dataclass(frozen=True)
class CurveInfo:
    """How the inner solve ended for each curve, every field ``(*batch)``.

    ``converged``: a stopping test of :func:`torchskin.fitting.levenberg_marquardt.minimize`
    passed (step or gradient below the tolerance, a reduction below the loss's resolution, or
    no step lowers the loss), or a Newton step was shorter than √tolerance
    (:func:`.newton.newton_polish`); ``no_data``: the curve has no signal to fit
    (:func:`no_signal`); ``iterations``: iterations taken (Levenberg–Marquardt and Newton);
    ``step``: the last accepted step (max norm in the unit box of the bounds).
    """

    converged: Tensor
    no_data: Tensor
    iterations: Tensor
    step: Tensor

    @property
    def status(self) -> np.ndarray:
        """``"converged"``, ``"max_iter"`` (stopped by the iteration cap) or ``"no_data"`` per curve."""
        conv, empty = self.converged.cpu().numpy(), self.no_data.cpu().numpy()
        return np.where(empty, "no_data", np.where(conv, "converged", "max_iter"))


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
            model = build_model(settings.model, batch_shape=data.batch_shape, dtype=torch.float64,
                                device=radiance.device, **settings.model_kwargs())
            space = settings.space(like=inputs[0])
            obj = Objective(model, data, space, settings.normalization, torch.float64)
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
    def forward(self, radiance: Tensor, theta_i, theta_s=None, phi_s=None, valid: Tensor | None = None,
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
