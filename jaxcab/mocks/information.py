"""Signal-to-noise and lensing information of the arcs (paper Appendix A).

Units: pixel values are count rates per pixel (counts/s, the imaging convention of
:mod:`jaxcab.imaging.noise`); ``noise`` is ``(sigma_bkg, t_exp)`` (background rms in counts/s
per pixel, exposure time in s), or any object with ``sigma_bkg`` and ``t_exp`` attributes
(e.g. :class:`jaxcab.imaging.noise.NoiseModel`); default the paper's (0.0058, 1428).

    SNR_pix      = s / sqrt(s / t_exp + sigma_bkg²)
    SNR_arc,pix  = s_arc / sqrt(s / t_exp + sigma_bkg²)
    SNR_arc      = S_arc / sqrt(S_tot / t_exp + sigma_bkg² N_arc),  over the pixels with
                   1_i = 1(SNR_arc,pix > 1): N_arc = sum 1_i, S_tot = sum s 1_i,
                   S_arc = sum s_arc 1_i
    P_i          = [delta_ref / |r_i - 1/s_tan| + s_tan delta_ref / |phi_i - phi_0|]^-1
    P_tot(C_j)   = sum_{i in C_j} P_i SNR_arc,pix 1_i,        P_min = min_j P_tot(C_j)

``s`` is the total model (arc + quasar), ``s_arc`` the extended source alone; negative model
values count as 0 in the shot-noise variance. (The text before the paper's SNR_arc equation
says "pixels with SNR_pix > 1", the equation and the brief use SNR_arc,pix > 1: the latter is
implemented.)

P_i, the constraining power of pixel i on the log-magnification at the image theta_0: (r_i,
phi_i) are the polar coordinates of the pixel centre around the centre of curvature
theta_c = theta_0 - e_rad / s_tan, (1/|s_tan|, phi_0) those of theta_0, so
|r_i - 1/|s_tan|| is the pixel's radial distance from the arc's circle and
|phi_i - phi_0| / |s_tan| (angle wrapped into (-pi, pi]) its distance along the circle;
P_i = d_rad d_tan / (delta_ref (d_rad + d_tan)), written so that it is 0, not NaN, on the
circle and on the radial line through theta_0 (where the pixel constrains one stretch only).
The sign of s_tan (jaxcab's :class:`~jaxcab.lensing.CurvedArcQuantities` convention) only
says on which side theta_c lies; for |s_tan| < 1e-8 / arcsec the straight-arc limit
(distances along e_rad and e_tan) is used. As in the paper's equation, the stretches
lambda_tan, lambda_rad of its derivation do not appear. delta_ref = max(pixel size, sigma_PSF)
(:func:`reference_precision`).

All functions take pixel arrays of any shape (jax.numpy; they can be jitted over the pixel
values, positions and CAB quantities, with ``noise`` and ``delta_ref`` plain numbers), except
the amplitude solve, which runs on the host.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float
from scipy.optimize import brentq

DEFAULT_NOISE = (0.0058, 1428.0)
"""The paper's HST-like (sigma_bkg [counts/s/pixel], t_exp [s])."""
P_MIN_TOLERANCE = 0.05
"""Relative tolerance on P_min of :func:`amplitude_for_p_min` (the issue's acceptance)."""
_S_TAN_STRAIGHT = 1e-8  # 1/arcsec: below, the arc is treated as straight

Pixels = Float[ArrayLike, "*shape"]


def _noise(noise) -> tuple[float, float]:
    if hasattr(noise, "sigma_bkg") and hasattr(noise, "t_exp"):
        sigma_bkg, t_exp = noise.sigma_bkg, noise.t_exp
    else:
        try:
            sigma_bkg, t_exp = noise
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"noise must be (sigma_bkg, t_exp) or have .sigma_bkg and .t_exp, got {noise!r}"
            ) from err
    sigma_bkg, t_exp = float(sigma_bkg), float(t_exp)
    if not (np.isfinite(sigma_bkg) and sigma_bkg > 0 and np.isfinite(t_exp) and t_exp > 0):
        raise ValueError(f"sigma_bkg and t_exp must be finite and > 0, got {sigma_bkg}, {t_exp}")
    return sigma_bkg, t_exp


def reference_precision(pixel_scale: float, sigma_psf: float) -> float:
    """delta_ref = max(pixel size, sigma_PSF) (arcsec)."""
    return float(max(pixel_scale, sigma_psf))


def _pixel_rms(s, sigma_bkg, t_exp):
    return jnp.sqrt(jnp.maximum(jnp.asarray(s, jnp.float64), 0.0) / t_exp + sigma_bkg**2)


def pixel_snr(s: Pixels, noise: Any = DEFAULT_NOISE) -> Float[Array, "*shape"]:
    """SNR_pix = s / sqrt(s / t_exp + sigma_bkg²) of the total model ``s``."""
    sigma_bkg, t_exp = _noise(noise)
    return jnp.asarray(s, jnp.float64) / _pixel_rms(s, sigma_bkg, t_exp)


def arc_pixel_snr(s_arc: Pixels, s: Pixels, noise: Any = DEFAULT_NOISE) -> Float[Array, "*shape"]:
    """SNR_arc,pix = s_arc / sqrt(s / t_exp + sigma_bkg²): the arc's signal over the noise of
    the total model ``s``."""
    sigma_bkg, t_exp = _noise(noise)
    return jnp.asarray(s_arc, jnp.float64) / _pixel_rms(s, sigma_bkg, t_exp)


def snr_arc(s_arc: Pixels, s: Pixels, noise: Any = DEFAULT_NOISE) -> Float[Array, ""]:
    """Total SNR of the arcs over the pixels where SNR_arc,pix > 1 (0 if there are none)."""
    sigma_bkg, t_exp = _noise(noise)
    s_arc = jnp.asarray(s_arc, jnp.float64)
    s = jnp.asarray(s, jnp.float64)
    on = arc_pixel_snr(s_arc, s, noise) > 1.0
    n_arc = jnp.sum(on)
    s_tot = jnp.sum(jnp.where(on, s, 0.0))
    s_arc_sum = jnp.sum(jnp.where(on, s_arc, 0.0))
    var = jnp.maximum(s_tot, 0.0) / t_exp + sigma_bkg**2 * n_arc
    ok = var > 0.0
    return jnp.where(ok, s_arc_sum / jnp.sqrt(jnp.where(ok, var, 1.0)), 0.0)


def constraining_power(
    x_pix: Pixels,
    y_pix: Pixels,
    cab: Any,
    image_xy: tuple[float, float],
    delta_ref: float,
) -> Float[Array, "*shape"]:
    """P_i of each pixel centre (``x_pix``, ``y_pix``, arcsec) for the image at ``image_xy``
    whose CAB quantities are ``cab`` (anything with scalar ``phi_tan`` and ``s_tan``, e.g. a
    :class:`~jaxcab.lensing.CurvedArcQuantities` at that image); ``delta_ref`` in arcsec."""
    if not (np.isfinite(delta_ref) and delta_ref > 0):
        raise ValueError(f"delta_ref must be finite and > 0 (arcsec), got {delta_ref!r}")
    x = jnp.asarray(x_pix, jnp.float64)
    y = jnp.asarray(y_pix, jnp.float64)
    phi_t = jnp.asarray(cab.phi_tan, jnp.float64)
    s_t = jnp.asarray(cab.s_tan, jnp.float64)
    x0, y0 = (jnp.asarray(v, jnp.float64) for v in image_xy)
    e_tan = (jnp.cos(phi_t), jnp.sin(phi_t))
    e_rad = (jnp.sin(phi_t), -jnp.cos(phi_t))
    dx, dy = x - x0, y - y0

    curved = jnp.abs(s_t) >= _S_TAN_STRAIGHT
    s_safe = jnp.where(curved, s_t, 1.0)
    radius = 1.0 / jnp.abs(s_safe)
    # centre of curvature, and the unit vector from it to theta_0
    ux, uy = jnp.sign(s_safe) * e_rad[0], jnp.sign(s_safe) * e_rad[1]
    cx, cy = x0 - radius * ux, y0 - radius * uy
    r_i = jnp.hypot(x - cx, y - cy)
    dphi = jnp.arctan2(y - cy, x - cx) - jnp.arctan2(uy, ux)
    dphi = jnp.mod(dphi + jnp.pi, 2.0 * jnp.pi) - jnp.pi
    d_rad = jnp.where(curved, jnp.abs(r_i - radius), jnp.abs(dx * e_rad[0] + dy * e_rad[1]))
    d_tan = jnp.where(curved, jnp.abs(dphi) * radius, jnp.abs(dx * e_tan[0] + dy * e_tan[1]))
    total = d_rad + d_tan
    ok = total > 0.0
    return jnp.where(ok, d_rad * d_tan / (delta_ref * jnp.where(ok, total, 1.0)), 0.0)


def lensing_information(
    x_pix: Pixels,
    y_pix: Pixels,
    snr_arc_pix: Pixels,
    cab: Any,
    image_xy: tuple[float, float],
    delta_ref: float,
) -> Float[Array, "*shape"]:
    """Each pixel's term of P_tot: P_i SNR_arc,pix 1(SNR_arc,pix > 1)."""
    snr = jnp.asarray(snr_arc_pix, jnp.float64)
    p = constraining_power(x_pix, y_pix, cab, image_xy, delta_ref)
    return jnp.where(snr > 1.0, p * snr, 0.0)


def p_tot(
    x_pix: Pixels,
    y_pix: Pixels,
    s_arc: Pixels,
    s: Pixels,
    cab: Any,
    image_xy: tuple[float, float],
    delta_ref: float,
    noise: Any = DEFAULT_NOISE,
) -> Float[Array, ""]:
    """P_tot of one cutout: the sum of :func:`lensing_information` over its pixels."""
    snr = arc_pixel_snr(s_arc, s, noise)
    return jnp.sum(lensing_information(x_pix, y_pix, snr, cab, image_xy, delta_ref))


def p_min(p_tots: Sequence[float] | Float[ArrayLike, " n"]) -> Float[Array, ""]:
    """P_min = the smallest P_tot of the cutouts."""
    p = jnp.asarray(p_tots, jnp.float64)
    if p.ndim != 1 or p.shape[0] == 0:
        raise ValueError(f"p_min needs a non-empty 1-D sequence, got shape {p.shape}")
    return jnp.min(p)


# ------------------------------------------------------------------------------------------
# the source amplitude for a target P_min


class ArcCutout(NamedTuple):
    """One cutout for :func:`amplitude_for_p_min`: pixel centres ``x``, ``y`` (arcsec), the
    arc's model ``s_arc`` at unit source amplitude, the part of the model that does not scale
    with it ``s_fixed`` (the quasar), ``cab`` and ``image_xy`` of its image."""

    x: Pixels
    y: Pixels
    s_arc: Pixels
    s_fixed: Pixels
    cab: Any
    image_xy: tuple[float, float]


def _prepared(cutouts, delta_ref):
    out = []
    for c in cutouts:
        p = np.asarray(constraining_power(c.x, c.y, c.cab, c.image_xy, delta_ref)).ravel()
        s_arc = np.broadcast_to(np.asarray(c.s_arc, float), np.shape(c.x)).ravel()
        s_fix = np.broadcast_to(np.asarray(c.s_fixed, float), np.shape(c.x)).ravel()
        out.append((p, s_arc, s_fix))
    if not out:
        raise ValueError("need at least one cutout")
    return out


def _p_min_prepared(amplitude, prepared, sigma_bkg, t_exp) -> float:
    values = []
    for p, s_arc, s_fix in prepared:
        arc = amplitude * s_arc
        snr = arc / np.sqrt(np.maximum(arc + s_fix, 0.0) / t_exp + sigma_bkg**2)
        values.append(float(np.sum(np.where(snr > 1.0, p * snr, 0.0))))
    return min(values)


def p_min_of_amplitude(
    amplitude: float,
    cutouts: Sequence[ArcCutout],
    delta_ref: float,
    noise: Any = DEFAULT_NOISE,
) -> float:
    """P_min when the arc light is ``amplitude`` times ``s_arc`` (numpy, on the host)."""
    sigma_bkg, t_exp = _noise(noise)
    return _p_min_prepared(float(amplitude), _prepared(cutouts, delta_ref), sigma_bkg, t_exp)


def amplitude_for_p_min(
    target: float,
    cutouts: Sequence[ArcCutout],
    delta_ref: float,
    noise: Any = DEFAULT_NOISE,
    *,
    initial: float = 1.0,
    tolerance: float = P_MIN_TOLERANCE,
) -> float:
    """The source amplitude A at which P_min(A) = ``target``.

    P_min is non-decreasing in A: each pixel's SNR_arc,pix = A s_arc / sqrt((A s_arc +
    s_fixed) / t_exp + sigma_bkg²) grows with A and pixels only join the sum. It is a step
    function, though (a pixel joins with its whole P_i when its SNR crosses 1), so the root is
    found by bracketing (factors of 10 from ``initial``) and ``brentq`` on log A, then the
    side of the final step closer to the target is kept. Raises ``RuntimeError`` unless P_min
    is then within ``tolerance`` (relative) of the target, or if no bracket is found for A in
    [1e-12, 1e12] x ``initial``.
    """
    target = float(target)
    if not (np.isfinite(target) and target > 0):
        raise ValueError(f"target must be finite and > 0, got {target!r}")
    if not (np.isfinite(initial) and initial > 0):
        raise ValueError(f"initial must be finite and > 0, got {initial!r}")
    sigma_bkg, t_exp = _noise(noise)
    prepared = _prepared(cutouts, delta_ref)

    def excess(log_a):
        return _p_min_prepared(float(np.exp(log_a)), prepared, sigma_bkg, t_exp) - target

    lo = hi = float(np.log(initial))
    step = float(np.log(10.0))
    f_lo = f_hi = excess(lo)
    for _ in range(24):
        if f_lo < 0.0 <= f_hi:
            break
        if f_hi < 0.0:
            lo, f_lo = hi, f_hi
            hi += step
            f_hi = excess(hi)
        else:
            hi, f_hi = lo, f_lo
            lo -= step
            f_lo = excess(lo)
    else:
        raise RuntimeError(
            f"amplitude_for_p_min: P_min never brackets {target} for amplitudes in "
            f"[{np.exp(lo):.3g}, {np.exp(hi):.3g}]"
        )
    root = brentq(excess, lo, hi, xtol=1e-13, rtol=1e-13)
    candidates = [root - 1e-11, root, root + 1e-11]  # both sides of a step at the root
    best = min(candidates, key=lambda la: abs(excess(la)))
    amp = float(np.exp(best))
    reached = excess(best) + target
    if abs(reached / target - 1.0) > tolerance:
        raise RuntimeError(
            f"amplitude_for_p_min: P_min jumps across the target {target} at amplitude "
            f"{amp:.6g} (reaches {reached:.6g}); a single pixel carries more than "
            f"{tolerance:.0%} of it: use more pixels or a looser tolerance"
        )
    return amp
