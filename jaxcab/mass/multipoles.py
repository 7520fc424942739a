"""Elliptical multipoles of Paugnat & Gilman (2025), the paper's Eq. ell_multipole.

    kappa_m = theta_E a_m cos[m (varphi - phi_m)] / (2 R),
    R = sqrt(q x1² + x2² / q),   varphi = arctan2(x2, q x1)   (the eccentric anomaly),

with (x1, x2) the offsets from the centre rotated by the reference ellipse's position angle
``phi``, so that ``phi_m`` is measured from the ellipse's major axis. The amplitude is
normalised as in lenstronomy 1.14.2 (``a_m theta_E``, not the 1.12.4 ``a_m theta_E / sqrt(q)``).

The maths. kappa = K(t) / r is homogeneous of degree -1 (t the polar angle), so the complex
deflection alpha = alpha_x + i alpha_y depends on r only through a logarithm and obeys
d alpha / dt = 2 i K(t) e^{it}. Changed to the eccentric anomaly u this is, per unit
a_m theta_E, with eps = (1 - q) / (1 + q) and s = sqrt(q) / (1 + q),

    2 i K e^{it} dt = 2 i s cos[m (u - phi_m)] e^{iu} / (1 + eps e^{2iu}) du,

whose antiderivative in zeta = e^{iu} is a sum of zeta^k S_k(-eps zeta²) with
S_k(x) = sum_j x^j / (2j + k) = 2F1(1, k/2; k/2 + 1; x) / k: an arctanh (odd k) or a log
(even k) in closed form, a short power series for small eps (q -> 1), where the closed form
cancels. For odd m the density has a dipole harmonic, which gives
C ln(r / theta_E) + i C (varphi - t) with C = s (-eps)^((m-1)/2) e^{i m phi_m}, and the free
constant deflection is fixed to lenstronomy 1.14.2's (whose odd-m potential carries the
``r_E = theta_E`` log); for m = 4 it is zero. q = 1 gives exactly the circular multipole
(lenstronomy's ``MULTIPOLE``), continuously: the series is analytic in eps.

The potential follows from homogeneity: psi = x . alpha - C . x.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import as_float, check_range, nan_unless, not_centre
from jaxcab.mass.base import LensProfile, _broadcast

ALLOWED_M = (1, 3, 4)
Coord = Float[ArrayLike, "*shape"]
Field = Float[Array, "*shape"]

# S_k switches from its power series to the closed form at |x| = _X_SWITCH (eps = 0.25, i.e.
# q = 0.6). There the series' truncation error is _X_SWITCH**_N_SERIES / 60 ~ 1e-19 and the
# closed form, whose upward recursion divides by x twice, loses ~1e-15 / _X_SWITCH² ~ 2e-14.
_X_SWITCH = 0.25
_N_SERIES = 28
# Radii are floored at _R_FLOOR (arcsec) in ln r and in R, as lenstronomy does, so values
# and gradients stay finite at the centre (where the m = 1, 3 deflection diverges as ln r).
_R_FLOOR = 1e-6
_LOG2 = math.log(2.0)


def _horner(x, k: int):
    """sum_{j < _N_SERIES} x^j / (2j + k)."""
    acc = jnp.zeros_like(x) + 1.0 / (2 * (_N_SERIES - 1) + k)
    for j in range(_N_SERIES - 2, -1, -1):
        acc = acc * x + 1.0 / (2 * j + k)
    return acc


def _s_odd(x, w, big):
    """(S_1, S_3, S_5) at x, for |x| < 1; ``big`` (a scalar) picks the closed form.

    ``w`` is a square root of x; it is only read where ``big`` holds. One branch is computed
    (``lax.cond`` on the scalar; under ``vmap`` over models it becomes a select of both).
    """

    def series(x, w):  # the stable downward recursion S_k = 1/k + x S_{k+2}
        s5 = _horner(x, 5)
        s3 = 1.0 / 3.0 + x * s5
        return 1.0 + x * s3, s3, s5

    def closed(x, w):  # S_1 = arctanh(w) / w and the upward recursion
        xc = w * w
        c1 = jnp.arctanh(w) / w
        c3 = (c1 - 1.0) / xc
        return c1, c3, (c3 - 1.0 / 3.0) / xc

    # w kept away from 0 for the branch not taken (a vmapped cond evaluates and
    # differentiates both)
    return jax.lax.cond(big, closed, series, x, jnp.where(big, w, 0.5))


def _s_even(x, big):
    """(S_2, S_4) at x, for |x| < 1; ``big`` (a scalar) picks the closed form (one branch
    computed, as in :func:`_s_odd`)."""

    def series(x, xc):
        s4 = _horner(x, 4)
        return 0.5 + x * s4, s4

    def closed(x, xc):
        # -log(1 - x) = 2 arctanh(x / (2 - x)); XLA's complex arctanh is accurate to ~1e-15
        # here, its complex log only to ~3e-14
        c2 = jnp.arctanh(xc / (2.0 - xc)) / xc
        return c2, (c2 - 0.5) / xc

    return jax.lax.cond(big, closed, series, x, jnp.where(big, x, 0.5))


def _angular(m: int, eps, zeta, em, ep):
    """G(zeta) = e^{-im phi_m} H_{m+1}(zeta) + e^{im phi_m} H_{1-m}(zeta), |zeta| = 1.

    H_k is the antiderivative of zeta^{k-1} / (1 + eps zeta²) (its secular 1/zeta part left
    out); for k <= 0 the negative powers are split off exactly before the series remainder.
    """
    x = -eps * zeta * zeta
    big = eps >= _X_SWITCH
    zc = jnp.conj(zeta)  # 1 / zeta
    if m == 1:
        s2, _ = _s_even(x, big)
        return zeta**2 * s2 * (em - eps * ep)
    if m == 3:
        s2, s4 = _s_even(x, big)
        return em * zeta**4 * s4 + ep * (-0.5 * zc**2 + eps**2 * zeta**2 * s2)
    # m == 4: x = w² with w = i sqrt(eps) zeta
    w = 1j * jnp.sqrt(jnp.where(big, eps, 0.25)) * zeta
    s1, _, s5 = _s_odd(x, w, big)
    return em * zeta**5 * s5 + ep * (-(zc**3) / 3.0 + eps * zc + eps**2 * zeta * s1)


def _lenstronomy_constant(m: int, phi_m, q, eps):
    """lenstronomy 1.14.2's deflection per unit a_m theta_E at r = theta_E on the +x1 axis.

    Its closed forms, rewritten in eps so that they stay accurate as q -> 1 (log q =
    -2 eps S_1(eps²)); they fix the free constant deflection of the odd multipoles.
    """
    e = eps + 0j
    big = eps * eps >= _X_SWITCH
    s1, s3, _ = _s_odd(e * e, e, big)  # S_k(eps²)
    p = 1.0 + eps
    if m == 1:
        k0 = 0.5 * (1.0 + 0.25 * _LOG2)
        re = k0 * eps + 0.5 * q * p**2 * s1
        im = -k0 * eps / q
        return jnp.sqrt(q) * (jnp.cos(phi_m) * re + 1j * jnp.sin(phi_m) * im)
    re = p / 8.0 * (-_LOG2 * eps - 4.0 * eps * s3 + 4.0 * eps**2 * s1) - 0.125 - 0.5 * eps * p
    im = p / 8.0 * (-_LOG2 * eps + (4.0 * eps**2 - 3.0) / (1.0 - eps))
    return jnp.sqrt(q) * (jnp.cos(3.0 * phi_m) * re + 1j * jnp.sin(3.0 * phi_m) * im)


def _as_order(m):
    """Integers (numpy ones included) become a plain int; anything else is left for the check."""
    if isinstance(m, (int, np.integer)) and not isinstance(m, bool):
        return int(m)
    return m


class EllipticalMultipole(LensProfile):
    """Elliptical multipole of order m in {1, 3, 4} (Paugnat & Gilman 2025, Eq. ell_multipole).

    kappa = theta_E a_m cos[m (varphi - phi_m)] / (2 R), R = sqrt(q x1² + x2²/q),
    varphi = arctan2(x2, q x1), (x1, x2) the offsets from the centre rotated by ``phi``.

    Fields: ``m`` (static int: 1, 3 or 4), ``a_m`` (dimensionless amplitude, normalised at the
    Einstein radius), ``phi_m`` (rad, from the reference ellipse's major axis: phi_4 = 0 is a
    disky m = 4 aligned with the ellipse), ``q`` (axis ratio of the reference ellipse, (0, 1];
    accurate to ~1e-14 for q >= 0.2), ``phi`` (rad, the ellipse's position angle, CCW from +x),
    ``theta_E`` (arcsec, > 0; the amplitude scale and, for odd m, the radius where the ln r
    term of the deflection vanishes), ``center_x``, ``center_y`` (arcsec).

    At phi = 0 it equals lenstronomy 1.14.2's ``MULTIPOLE_ELL`` with ``a_m -> a_m theta_E``,
    ``r_E -> theta_E`` (constant deflection included). Radii below 1e-6 arcsec are floored in
    ln r and R, so values and gradients are finite at the centre. NaN coordinates give NaN;
    under ``jit`` (traced, unvalidated fields) q <= 0 or theta_E <= 0 give NaN (q > 1 is the
    analytic continuation of the formulas).
    """

    m: int = eqx.field(static=True, converter=_as_order)
    a_m: float = eqx.field(converter=as_float)
    phi_m: float = eqx.field(converter=as_float)
    q: float = eqx.field(converter=as_float)
    phi: float = eqx.field(converter=as_float)
    theta_E: float = eqx.field(converter=as_float)
    center_x: float = eqx.field(converter=as_float, default=0.0)
    center_y: float = eqx.field(converter=as_float, default=0.0)

    def __check_init__(self):
        owner = "EllipticalMultipole"
        if not (type(self.m) is int and self.m in ALLOWED_M):
            raise ValueError(f"{owner}.m must be an int in {ALLOWED_M}, got {self.m!r}")
        check_range("a_m", self.a_m, owner=owner)
        check_range("phi_m", self.phi_m, owner=owner)
        check_range("q", self.q, 0.0, 1.0, lo_open=True, owner=owner)
        check_range("phi", self.phi, owner=owner)
        check_range("theta_E", self.theta_E, 0.0, lo_open=True, owner=owner)
        check_range("center_x", self.center_x, owner=owner)
        check_range("center_y", self.center_y, owner=owner)

    def _frame(self, x, y):
        """Rotated offsets (x1, x2), their safe copies (x1 = 1, x2 = 0 at the centre), r²."""
        x, y = _broadcast(x, y)
        dx, dy = x - self.center_x, y - self.center_y
        c, s = jnp.cos(self.phi), jnp.sin(self.phi)
        # traced fields are not validated: q <= 0 or theta_E <= 0 make every output NaN
        x1, x2 = nan_unless((self.q > 0.0) & (self.theta_E > 0.0), c * dx + s * dy,
                            -s * dx + c * dy)
        r2 = x1 * x1 + x2 * x2
        ok = not_centre(r2)  # NaN coordinates propagate
        return x1, x2, jnp.where(ok, x1, 1.0), jnp.where(ok, x2, 0.0), r2

    def _unit_deflection(self, x1s, x2s, r2):
        """Complex deflection per unit a_m theta_E in the rotated frame, and C."""
        m, q = self.m, self.q
        eps = (1.0 - q) / (1.0 + q)
        s = jnp.sqrt(q) / (1.0 + q)
        zeta = (q * x1s + 1j * x2s) / jnp.sqrt(q * q * x1s * x1s + x2s * x2s)
        em = jnp.exp(-1j * m * self.phi_m)
        ep = jnp.conj(em)
        alpha = s * _angular(m, eps, zeta, em, ep)
        if m == 4:
            return alpha, jnp.zeros((), dtype=alpha.dtype)
        cdip = s * ep * (1.0 if m == 1 else -eps)
        a0 = _lenstronomy_constant(m, self.phi_m, q, eps) - s * _angular(
            m, eps, jnp.ones((), dtype=zeta.dtype), em, ep
        )
        ln_r = 0.5 * jnp.log(jnp.maximum(r2, _R_FLOOR**2)) - jnp.log(self.theta_E)
        # varphi - t, continuous across the negative x1 axis
        dvt = jnp.arctan2((1.0 - q) * x1s * x2s, q * x1s * x1s + x2s * x2s)
        return alpha + a0 + cdip * (ln_r + 1j * dvt), cdip

    def deflection(self, x: Coord, y: Coord) -> tuple[Field, Field]:
        """Deflection (alpha_x, alpha_y) in arcsec at points (x, y) in arcsec.

        Differentiated in (x, y) by the closed-form Hessian (:func:`_deflection_jvp`), in
        the parameters by autodiff of the deflection.
        """
        x, y = _broadcast(x, y)
        return _deflection(self, x, y)

    def _deflection(self, x, y):
        _, _, x1s, x2s, r2 = self._frame(x, y)
        alpha, _ = self._unit_deflection(x1s, x2s, r2)
        alpha = self.a_m * self.theta_E * jnp.exp(1j * self.phi) * alpha
        return jnp.real(alpha), jnp.imag(alpha)

    def _position_jvp(self, x, y, dx, dy):
        """d alpha along (dx, dy), from kappa and the dipole coefficient only (no S_k).

        kappa = K(t)/r is homogeneous of degree -1, so in the rotated frame (polar angle t,
        per unit a_m theta_E) d_r alpha = rho C / r (rho = 1 outside the ln r floor, 0
        inside) and d_t alpha / (i r) = 2 e^{it} kappa - C / r. Hence
        d alpha / dz = kappa + (rho - 1) C e^{-it} / (2r) and
        d alpha / dz-bar = (1 + rho) C e^{it} / (2r) - e^{2it} kappa (the shear, outside the
        floor); the full d alpha = a_m theta_E [d alpha/dz dz + e^{2i phi} d alpha/dz-bar dz*].
        """
        x1, x2, x1s, x2s, r2 = self._frame(x, y)
        q, m = self.q, self.m
        ok = not_centre(r2)
        r = jnp.sqrt(jnp.where(ok, r2, 1.0))
        d = jnp.sqrt(q * q * x1s * x1s + x2s * x2s)
        zeta = (q * x1s + 1j * x2s) / d
        kappa = 0.5 * jnp.sqrt(q) * jnp.real(zeta**m * jnp.exp(-1j * m * self.phi_m)) / d
        eit = (x1s + 1j * x2s) / r
        if m == 4:
            d_z = kappa + 0j
            d_zbar = -(eit**2) * kappa
        else:
            eps = (1.0 - q) / (1.0 + q)
            c = jnp.sqrt(q) / (1.0 + q) * jnp.exp(1j * m * self.phi_m) * (
                1.0 if m == 1 else -eps)
            rho = (r2 > _R_FLOOR**2).astype(r.dtype)
            d_z = kappa + (rho - 1.0) * c * jnp.conj(eit) / (2.0 * r)
            d_zbar = (1.0 + rho) * c * eit / (2.0 * r) - eit**2 * kappa
        dz = dx + 1j * dy
        d_alpha = self.a_m * self.theta_E * (
            d_z * dz + jnp.exp(2j * self.phi) * d_zbar * jnp.conj(dz))
        d_alpha = jnp.where(ok, d_alpha, 0.0)  # the centre: x1s, x2s are constants there
        return jnp.real(d_alpha), jnp.imag(d_alpha)

    def potential(self, x: Coord, y: Coord) -> Field:
        """Lensing potential (arcsec²), psi = x . alpha - C . x (0 at the centre)."""
        x1, x2, x1s, x2s, r2 = self._frame(x, y)
        alpha, cdip = self._unit_deflection(x1s, x2s, r2)
        xc = x1 - 1j * x2
        return self.a_m * self.theta_E * (jnp.real(alpha * xc) - jnp.real(cdip * xc))

    def convergence(self, x: Coord, y: Coord) -> Field:
        """kappa = theta_E a_m cos[m (varphi - phi_m)] / (2 R), closed form."""
        _, _, x1s, x2s, r2 = self._frame(x, y)
        q = self.q
        d = jnp.sqrt(q * q * x1s * x1s + x2s * x2s)
        zeta = (q * x1s + 1j * x2s) / d
        cos_m = jnp.real(zeta**self.m * jnp.exp(-1j * self.m * self.phi_m))
        r = jnp.sqrt(x1s * x1s + x2s * x2s)
        r_floor = jnp.sqrt(jnp.maximum(r2, _R_FLOOR**2))
        big_r = d / jnp.sqrt(q) * (r_floor / r)
        return 0.5 * self.a_m * self.theta_E * cos_m / big_r


def _is_zero(t) -> bool:
    return isinstance(t, SymbolicZero)


@jax.custom_jvp
def _deflection(lens: EllipticalMultipole, x: Array, y: Array) -> tuple[Array, Array]:
    return lens._deflection(x, y)


def _deflection_jvp(primals, tangents):
    """JVP of the deflection: the position part in closed form (the Hessian of a convergence
    ~ K(t)/r needs no S_k: the branches of the closed form and series are not differentiated,
    which made the autodiff Hessian slow), the parameter part (only when the parameters carry
    tangents) by forward-mode autodiff of the deflection."""
    lens, x, y = primals
    d_lens, dx, dy = tangents
    ax, ay = lens._deflection(x, y)
    tx, ty = jnp.zeros_like(ax), jnp.zeros_like(ay)
    if not (_is_zero(dx) and _is_zero(dy)):
        dx = jnp.zeros_like(x) if _is_zero(dx) else dx
        dy = jnp.zeros_like(y) if _is_zero(dy) else dy
        px, py = lens._position_jvp(x, y, dx, dy)
        tx, ty = tx + px, ty + py
    leaves = jax.tree.leaves(d_lens, is_leaf=_is_zero)
    if not all(_is_zero(t) for t in leaves):
        # zeros shaped like the primal leaves (``SymbolicZero.instantiate`` fails under vmap)
        d_lens = jax.tree.map(lambda t, p: jnp.zeros_like(p) if _is_zero(t) else t, d_lens,
                              lens, is_leaf=_is_zero)
        _, (px, py) = jax.jvp(lambda lens_: lens_._deflection(x, y), (lens,), (d_lens,))
        tx, ty = tx + px, ty + py
    return (ax, ay), (tx, ty)


_deflection.defjvp(_deflection_jvp, symbolic_zeros=True)
