"""Plain-NumPy implementations of the model equations, written straight from the equations of the conventions page.

They are the independent check for the torch models (tests compare the two) and
the baseline of ``experiments/bench_models.py``. They use the textbook angle form
(asin, sin/tan-free Fresnel amplitudes) and are not differentiable.
"""
from __future__ import annotations

import numpy as np


def fresnel(alpha_i, r):
    """Unpolarized Fresnel reflectance from the amplitude coefficients."""
    ci = np.cos(alpha_i)
    st = np.sin(alpha_i) / r
    tir = st >= 1
    ct = np.sqrt(np.clip(1 - st ** 2, 0, None))
    rs = (ci - r * ct) / (ci + r * ct)
    rp = (r * ci - ct) / (r * ci + ct)
    return np.where(tir, 1.0, 0.5 * (rs ** 2 + rp ** 2))


def _surface(ti, ts, ps, s, correlation):
    vx = np.sin(ti) - np.sin(ts) * np.cos(ps)
    vy = -np.sin(ts) * np.sin(ps)
    vz = -(np.cos(ti) + np.cos(ts))
    q = (vx ** 2 + vy ** 2) / vz ** 2
    shape = np.exp(-q / (4 * s ** 2)) if correlation == "gaussian" else (1 + q / s ** 2) ** -1.5
    return (1 / s ** 2) * np.cos(ti) / vz ** 2 * shape


def layered(ti, ts, ps, slope, sub_slope, beta, n, absorption=0.0, correlation="gaussian"):
    """β L^sb + (1 − β) L^sf with the absorptive transmissions (a = 0 is R–H)."""
    ti_p = np.arcsin(np.sin(ti) / n)
    ts_p = np.arcsin(np.sin(ts) / n)
    t_in = (1 - fresnel(ti, n)) * (1 - absorption * np.cos(ti) ** 2)
    t_out = (1 - fresnel(ts_p, 1 / n)) * (1 - absorption * np.cos(ts) ** 2)
    d_omega = np.cos(ti) / (n ** 2 * np.cos(ti_p))
    sub = _surface(ti_p, ts_p, ps, sub_slope, correlation) * t_in * t_out * d_omega
    return beta * sub + (1 - beta) * _surface(ti, ts, ps, slope, correlation)


def oren_nayar(ti, ts, ps, sigma, rho):
    alpha, beta = np.maximum(ti, ts), np.minimum(ti, ts)
    c = np.cos(ps - np.pi)
    s2 = sigma ** 2
    c1 = 1 - 0.5 * s2 / (s2 + 0.33)
    c2 = np.where(c >= 0, 0.45 * s2 / (s2 + 0.09) * np.sin(alpha),
                  0.45 * s2 / (s2 + 0.09) * (np.sin(alpha) - (2 * beta / np.pi) ** 3))
    c3 = 0.125 * s2 / (s2 + 0.09) * (4 * alpha * beta / np.pi ** 2) ** 2
    l1 = rho / np.pi * np.cos(ti) * (c1 + c * c2 * np.tan(beta) + (1 - abs(c)) * c3 * np.tan((alpha + beta) / 2))
    l2 = 0.17 * rho ** 2 / np.pi * np.cos(ti) * s2 / (s2 + 0.13) * (1 - c * (2 * beta / np.pi) ** 2)
    return np.maximum(l1 + l2, 0.0)


def jensen(ti, ts, ps, sigma_s, sigma_a, eta):
    a = sigma_s / (sigma_s + sigma_a)
    f_dr = -1.440 / eta ** 2 + 0.710 / eta + 0.668 + 0.0636 * eta
    big_a = (1 + f_dr) / (1 - f_dr)
    root = np.sqrt(3 * (1 - a))
    rd = a / 2 * (1 + np.exp(-4 / 3 * big_a * root)) * np.exp(-root)
    return (1 - fresnel(ti, eta)) * rd * (1 - fresnel(ts, eta)) / np.pi * np.cos(ti)


def lambertian(ti, ts, ps, albedo):
    return albedo * np.cos(ti) / np.pi
