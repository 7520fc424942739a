"""Navarro-Frenk-White halo in lenstronomy's angular parametrisation (R_s, alpha_Rs).

With ``x = r / R_s`` and ``g1 = g(1) = 1 - ln 2``, the closed forms (Bartelmann 1996;
Golse & Kneib 2002) are

    alpha(r) = alpha_Rs g(x) / (g1 x)               (radial deflection, arcsec)
    psi(r)   = alpha_Rs R_s h(x) / (2 g1)           (potential, arcsec^2)
    kappa(r) = alpha_Rs F(x) / (2 g1 R_s)

    g(x) = ln(x/2) + C(x),   h(x) = ln^2(x/2) + (x^2 - 1) C(x)^2,   F(x) = (1 - C(x)) / (x^2 - 1)

where ``C = arctan(sqrt(u)) / sqrt(u)`` with ``u = x^2 - 1`` (``arctanh(sqrt(-u)) / sqrt(-u)``
for x < 1) is one analytic function of u. Three branches keep values and autodiff gradients
exact to rounding:

- ``|u| <= 0.1`` (x near 1): the power series ``F = sum_n (-u)^n / (2n + 3)``, ``C = 1 - u F``
  (the closed form of F loses ``eps / |u|`` there);
- ``u < -0.1``: forms rewritten with ``log1p`` so that the cancellation of ``ln(x/2)`` against
  ``arccosh(1/x)`` for x -> 0 is done analytically (g ~ x^2 ln(2/x) / 2, h ~ x^2 ln(2/x) / 2);
- ``u > 0.1``: the arctan forms.

Every branch is fed a "safe" input where it is not selected (double ``where``), so no NaN
reaches a gradient. At the centre the deflection and the potential are 0 (their limits);
the convergence is +inf there (log divergent) and, as for the SIS, autodiff of the deflection
returns a zero Hessian at exactly that point.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxcab import cosmology as _cosmology
from jaxcab._checks import as_float, check_range, nan_unless, not_centre
from jaxcab.mass.base import LensProfile, _broadcast

Coord = Float[ArrayLike, "*shape"]
Field = Float[Array, "*shape"]

_LN2 = float(np.log(2.0))
_G1 = 1.0 - _LN2  # g(1)
_SERIES_HALF_WIDTH = 0.1  # series in u = x^2 - 1 for |u| <= this
_N_SERIES = 18  # 0.1^18 / 39 < 1e-19: the truncation is below rounding
_X2_TINY = 1e-100  # x^2 below (r < 1e-50 R_s) is the centre: keeps 3rd derivatives (~x^-6) finite


def _branches(x2: Array):
    """Masks and safe arguments of the three branches for x^2 = (r / R_s)^2 > 0."""
    u = x2 - 1.0
    lo = u < -_SERIES_HALF_WIDTH
    hi = u > _SERIES_HALF_WIDTH
    mid = ~(lo | hi)
    x2_lo = jnp.where(lo, x2, 0.25)
    u_hi = jnp.where(hi, u, 1.0)
    u_mid = jnp.where(mid, u, 0.0)
    return lo, mid, hi, x2_lo, u_hi, u_mid


def _f_series(u: Array) -> Array:
    """F = (1 - C) / u = sum_{n>=0} (-u)^n / (2n + 3), by Horner, for |u| <= 0.1."""
    acc = jnp.full_like(u, 1.0 / (2 * _N_SERIES + 3))
    for n in range(_N_SERIES - 1, -1, -1):
        acc = 1.0 / (2 * n + 3) - u * acc
    return acc


def _lo_parts(x2: Array):
    """For x < 1: s = sqrt(1 - x^2), L = ln(2 / x), w = (s - 1) / 2 = -x^2 / (2 (1 + s))."""
    s = jnp.sqrt(1.0 - x2)
    ln2x = _LN2 - 0.5 * jnp.log(x2)
    w = -x2 / (2.0 * (1.0 + s))
    return s, ln2x, w, jnp.log1p(w)  # arccosh(1/x) = L + log1p(w)


def _g_over_x2(x2: Array) -> Array:
    """G(x) = g(x) / x^2, the deflection is alpha_vec = alpha_Rs G (dx, dy) / (g1 R_s)."""
    lo, mid, _, x2_lo, u_hi, u_mid = _branches(x2)
    s, ln2x, w, l1pw = _lo_parts(x2_lo)
    # g = L (1/s - 1) + ln((1 + s) / 2) / s, written without cancellation:
    g_lo = (ln2x - 0.5 * (l1pw / w)) / (s * (1.0 + s))
    c_mid = 1.0 - u_mid * _f_series(u_mid)
    g_mid = (0.5 * jnp.log1p(u_mid) - _LN2 + c_mid) / (1.0 + u_mid)
    su = jnp.sqrt(u_hi)
    g_hi = (0.5 * jnp.log1p(u_hi) - _LN2 + jnp.arctan(su) / su) / (1.0 + u_hi)
    return jnp.where(lo, g_lo, jnp.where(mid, g_mid, g_hi))


def _h(x2: Array) -> Array:
    """h(x), the potential is psi = alpha_Rs R_s h / (2 g1)."""
    lo, mid, _, x2_lo, u_hi, u_mid = _branches(x2)
    _, ln2x, _, l1pw = _lo_parts(x2_lo)
    # ln^2(2/x) - arccosh^2(1/x) = (a - b)(a + b) with a - b = -log1p(w)
    h_lo = -l1pw * (2.0 * ln2x + l1pw)
    c_mid = 1.0 - u_mid * _f_series(u_mid)
    h_mid = (0.5 * jnp.log1p(u_mid) - _LN2) ** 2 + u_mid * c_mid**2
    h_hi = (0.5 * jnp.log1p(u_hi) - _LN2) ** 2 + jnp.arctan(jnp.sqrt(u_hi)) ** 2
    return jnp.where(lo, h_lo, jnp.where(mid, h_mid, h_hi))


def _f(x2: Array) -> Array:
    """F(x), the convergence is kappa = alpha_Rs F / (2 g1 R_s)."""
    lo, mid, _, x2_lo, u_hi, u_mid = _branches(x2)
    s, ln2x, _, l1pw = _lo_parts(x2_lo)
    f_lo = ((ln2x + l1pw) / s - 1.0) / (s * s)
    f_mid = _f_series(u_mid)
    su = jnp.sqrt(u_hi)
    f_hi = (1.0 - jnp.arctan(su) / su) / u_hi
    return jnp.where(lo, f_lo, jnp.where(mid, f_mid, f_hi))


class NFW(LensProfile):
    """Spherical NFW halo, lenstronomy ``'NFW'`` convention.

    Fields: ``R_s`` (scale radius, arcsec, > 0), ``alpha_Rs`` (deflection at r = R_s, arcsec,
    >= 0), ``center_x``, ``center_y`` (arcsec). Build it from a physical halo with
    :meth:`NFW.from_m200`. See the module docstring for the formulas and the treatment of
    x = r / R_s = 1 and of the centre. NaN coordinates give NaN; under ``jit`` (traced,
    unvalidated fields) R_s <= 0 gives NaN.
    """

    R_s: float = eqx.field(converter=as_float)
    alpha_Rs: float = eqx.field(converter=as_float)
    center_x: float = eqx.field(converter=as_float, default=0.0)
    center_y: float = eqx.field(converter=as_float, default=0.0)

    def __check_init__(self):
        check_range("R_s", self.R_s, 0.0, lo_open=True, owner="NFW")
        check_range("alpha_Rs", self.alpha_Rs, 0.0, owner="NFW")
        check_range("center_x", self.center_x, owner="NFW")
        check_range("center_y", self.center_y, owner="NFW")

    def _x2(self, x, y):
        x, y = _broadcast(x, y)
        dx, dy = x - self.center_x, y - self.center_y
        (r_s,) = nan_unless(self.R_s > 0.0, self.R_s)  # traced fields: NaN, not a value
        x2 = (dx**2 + dy**2) / r_s**2
        ok = not_centre(x2, _X2_TINY)  # NaN coordinates propagate
        return dx, dy, jnp.where(ok, x2, 1.0), ok

    def deflection(self, x: Coord, y: Coord) -> tuple[Field, Field]:
        """(alpha_x, alpha_y) in arcsec; 0 at the centre."""
        dx, dy, x2, ok = self._x2(x, y)
        a = self.alpha_Rs / (_G1 * self.R_s) * _g_over_x2(x2)
        return jnp.where(ok, a * dx, 0.0), jnp.where(ok, a * dy, 0.0)

    def potential(self, x: Coord, y: Coord) -> Field:
        """psi in arcsec^2, normalised to psi(centre) = 0 (as lenstronomy)."""
        _, _, x2, ok = self._x2(x, y)
        return jnp.where(ok, self.alpha_Rs * self.R_s / (2.0 * _G1) * _h(x2), 0.0)

    def convergence(self, x: Coord, y: Coord) -> Field:
        """kappa (dimensionless); +inf at the centre (logarithmic divergence)."""
        _, _, x2, ok = self._x2(x, y)
        return jnp.where(ok, self.alpha_Rs / (2.0 * _G1 * self.R_s) * _f(x2), jnp.inf)

    @classmethod
    def from_m200(
        cls,
        m200,
        c200,
        z_lens,
        z_source,
        center_x=0.0,
        center_y=0.0,
        cosmology=None,
    ) -> NFW:
        """NFW of mass ``m200`` [M_sun] and concentration ``c200 = R200 / R_s`` at ``z_lens``.

        M200 is the mass inside R200, where the mean density is 200 rho_crit(z_lens). Runs
        outside ``jit`` (astropy distances); see :func:`m200_to_angles`. Array inputs give
        a model whose fields carry their broadcast shape (wrap it in ``StackedLens``).
        """
        R_s, alpha_Rs = m200_to_angles(m200, c200, z_lens, z_source, cosmology)
        fields = np.broadcast_arrays(
            R_s, alpha_Rs, np.asarray(center_x, dtype=float), np.asarray(center_y, dtype=float)
        )
        return cls(*(np.array(f) for f in fields))


def m200_to_angles(m200, c200, z_lens, z_source, cosmology=None) -> tuple[np.ndarray, np.ndarray]:
    """(R_s [arcsec], alpha_Rs [arcsec]) of an NFW halo with mass M200 [M_sun] and c200.

    Same conversion as lenstronomy's ``LensCosmo(z_lens, z_source, cosmo).nfw_physical2angle``:
    R200 = (3 M200 / (800 pi rho_crit(z_lens)))^(1/3), R_s = R200 / c200,
    rho_s = (200 / 3) rho_crit c200^3 / (ln(1 + c200) - c200 / (1 + c200)), and
    alpha_Rs = 4 rho_s R_s^2 g1 / (Sigma_crit D_d) (radians -> arcsec), with R_s (Mpc) -> arcsec
    by D_d. ``cosmology``: an astropy cosmology, Planck18 by default. NumPy, outside ``jit``.

    Raises ``ValueError`` unless m200 > 0, c200 > 0, z_source > z_lens > 0, all finite.
    """
    check_range("m200", m200, 0.0, lo_open=True, owner="NFW.from_m200")
    check_range("c200", c200, 0.0, lo_open=True, owner="NFW.from_m200")
    check_range("z_lens", z_lens, 0.0, lo_open=True, owner="NFW.from_m200")
    check_range("z_source", z_source, 0.0, lo_open=True, owner="NFW.from_m200")
    m = np.asarray(m200, dtype=float)
    c = np.asarray(c200, dtype=float)
    zl = np.asarray(z_lens, dtype=float)
    zs = np.asarray(z_source, dtype=float)
    if not np.all(zs > zl):
        raise ValueError(
            "NFW.from_m200: z_source must exceed z_lens, got "
            f"z_lens={zl.tolist()!r}, z_source={zs.tolist()!r}"
        )
    rho_c = _cosmology.rho_crit(zl, cosmology)  # M_sun / Mpc^3
    d_d = _cosmology.D_d(zl, cosmology)  # Mpc
    sig_c = _cosmology.sigma_crit(zl, zs, cosmology)  # M_sun / Mpc^2
    r200 = (3.0 * m / (4.0 * np.pi * 200.0 * rho_c)) ** (1.0 / 3.0)  # Mpc
    rs = r200 / c
    rho_s = 200.0 / 3.0 * rho_c * c**3 / (np.log1p(c) - c / (1.0 + c))
    alpha_rad = 4.0 * rho_s * rs**2 * _G1 / (sig_c * d_d)
    return rs / d_d / _cosmology.ARCSEC_RAD, alpha_rad / _cosmology.ARCSEC_RAD
