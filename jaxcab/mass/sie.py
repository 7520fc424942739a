"""Singular isothermal ellipsoid (SIE).

Convention (as lenstronomy ``SIE`` and ``EPL`` with ``gamma = 2``, i.e. the paper's EPL at t = 1)::

    kappa = theta_E / (2 sqrt(q x1² + x2² / q)),

with (x1, x2) the offsets from the centre rotated so that x1 lies along the major axis, at
angle ``phi`` counter-clockwise from +x. With ``b = theta_E sqrt(q)`` and
``psi = sqrt(q² x1² + x2²)``, the deflection in the rotated frame is (Kormann et al. 1994)::

    alpha_1 = b / sqrt(1 - q²) * atan(sqrt(1 - q²) x1 / psi)
    alpha_2 = b / sqrt(1 - q²) * atanh(sqrt(1 - q²) x2 / psi)

written here with one real function ``h(s, z) = atan(sqrt(s) z) / sqrt(s)`` continued to
``atanh`` for s < 0 and to its Taylor series near s = 0 (:func:`sie_values`), so the same
code is exact at q = 1 and analytic in q across q = 1: q > 1 is an SIE with axis ratio 1/q
rotated by pi/2. The SIE pieces (:func:`sie_values`, :func:`sie_inv_r`, :func:`dh_ds`) are
shared with the curved-arc model and the global search's closed-form Hessian. The
public :class:`SIE` restricts q to (0, 1]; the curved-arc model uses q > 1 internally.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import as_float, check_range, nan_unless, not_centre
from jaxcab.mass.base import LensProfile, _broadcast

# |s| below which atan(sqrt(s) z)/sqrt(s) is replaced by its series: at |s z²| <= 1e-3 six
# terms are exact to ~1e-19 and the closed form would lose ~3 digits in d/ds by cancellation.
_S_SERIES = 1e-3
# the same switch for d/ds of that function (see dh_ds)
_S_SERIES_DS = 0.05

Coord = Float[ArrayLike, "*shape"]
Field = Float[Array, "*shape"]


def sie_values(x1: Field, x2: Field, q2: Array) -> tuple[Field, ...]:
    """``(h1, h2, psi, ok, z1, z2)`` of the SIE in its frame, for any q² > 0: deflection
    ``b (h1, h2)``, ``psi = sqrt(q² x1² + x2²)``, ``ok`` False at the centre (h = z = 0 there).

    ``h1 = atan(sqrt(s) z1) / sqrt(s)``, ``h2 = atanh(sqrt(s) z2) / sqrt(s)`` with s = 1 - q²,
    z = x / psi, continued to atanh / atan for s < 0 and to their series near s = 0 (analytic
    in q² across 1). One arctan and one arctanh per point: the side of 1 that q² is on only
    swaps which component takes which (|sqrt(|s|) z| < 1 on each atanh branch).
    """
    psi2 = q2 * x1**2 + x2**2
    ok = not_centre(psi2)
    psi = jnp.sqrt(jnp.where(ok, psi2, 1.0))
    z1 = jnp.where(ok, x1 / psi, 0.0)
    z2 = jnp.where(ok, x2 / psi, 0.0)
    s = 1.0 - q2
    pos = s > _S_SERIES
    neg = s < -_S_SERIES
    rs = jnp.sqrt(jnp.where(pos, s, jnp.where(neg, -s, 1.0)))
    f_atan = jnp.arctan(rs * jnp.where(neg, z2, z1)) / rs
    # argument 0 on the series branch, where rs z = 1 would make it infinite
    f_atanh = jnp.arctanh(rs * jnp.where(pos, z2, jnp.where(neg, z1, 0.0))) / rs
    s_small = jnp.where(pos | neg, 0.0, s)
    h1 = jnp.where(pos, f_atan, jnp.where(neg, f_atanh, _atan_series(-s_small * z1**2, z1)))
    h2 = jnp.where(pos, f_atanh, jnp.where(neg, f_atan, _atan_series(s_small * z2**2, z2)))
    return h1, h2, psi, ok, z1, z2


def _atan_series(u: Field, z: Field) -> Field:
    """atan(sqrt(s) z) / sqrt(s) near s = 0: z (1 + u/3 + u²/5 + ...) with u = -s z²."""
    return z * (1.0 + u * (1 / 3 + u * (1 / 5 + u * (1 / 7 + u * (1 / 9 + u * (1 / 11))))))


def sie_inv_r(x1: Field, x2: Field, psi: Field, ok: Field) -> Field:
    """``1 / (psi r²)`` in the SIE's frame (0 at the centre): the SIE Jacobian there is
    ``d alpha_i / d x_j = b (r² delta_ij - x_i x_j)~ / (psi r²)``, i.e. ``b inv_r (x2², -x1 x2,
    x1²)`` for (11, 12, 22)."""
    return jnp.where(ok, 1.0 / (psi * jnp.where(ok, x1**2 + x2**2, 1.0)), 0.0)


def dh_ds(s: Array, z: Field, h: Field) -> Field:
    """d/ds of ``h(s, z) = atan(sqrt(s) z) / sqrt(s)`` given h (one of :func:`sie_values`'):
    ``(z / (1 + s z²) - h) / (2 s)``, its series for |s| <= 0.05.

    With ``u = -s z²`` (|u| <= 0.053 for the SIE, where z² <= 1 / q²): ``-z³ sum_j (j + 1)
    u^j / (2j + 3)``, 14 terms (exact to ~1e-19). The closed form cancels by ~|s z²|, which
    second derivatives (curved_arc_quantities) square: hence a wider series range than h's.
    """
    far = jnp.abs(s) > _S_SERIES_DS
    s_far = jnp.where(far, s, 1.0)
    closed = (z / (1.0 + s_far * z**2) - h) / (2.0 * s_far)
    u = -jnp.where(far, 0.0, s) * z**2
    coef = [(j + 1) / (2 * j + 3) for j in range(14)]
    poly = coef[-1]
    for c in coef[-2::-1]:
        poly = c + u * poly
    return jnp.where(far, closed, -(z**3) * poly)


def sie_deflection_rotated(x1: Array, x2: Array, b: Array, q2: Array) -> tuple[Array, Array]:
    """SIE deflection in its own frame, kappa = b / (2 sqrt(q² x1² + x2²)), for any q² > 0.

    ``b`` may have either sign (the deflection is linear in it). At the centre the deflection
    is set to 0 (its limit depends on the direction); values and gradients stay finite.

    Differentiated by a closed-form JVP (the SIE Hessian ``d alpha_i / d x_j = b (r² delta_ij
    - x_i x_j)~ / (psi r²)`` and the derivatives in ``b`` and ``q²``), not by autodiff through
    the three branches of ``_h``: it makes the reverse-mode gradient of a CAB ray shooting
    several times cheaper. Higher derivatives differentiate that rule (still exact).
    """
    x1, x2, b, q2 = (jnp.asarray(v, dtype=jnp.float64) for v in (x1, x2, b, q2))
    return _sie_rotated(x1, x2, b, q2)


@jax.custom_jvp
def _sie_rotated(x1, x2, b, q2):
    h1, h2 = sie_values(x1, x2, q2)[:2]
    return b * h1, b * h2


@_sie_rotated.defjvp
def _sie_deflection_rotated_jvp(primals, tangents):
    x1, x2, b, q2 = primals
    dx1, dx2, db, dq2 = tangents
    h1, h2, psi, ok, z1, z2 = sie_values(x1, x2, q2)
    s = 1.0 - q2
    inv = sie_inv_r(x1, x2, psi, ok)
    a11 = b * x2**2 * inv
    a12 = -b * x1 * x2 * inv
    a22 = b * x1**2 * inv
    half = 0.5 * x1**2 * inv
    a1q = b * (-dh_ds(s, z1, h1) - x1 * half)
    a2q = b * (dh_ds(-s, z2, h2) - x2 * half / q2)
    t1 = a11 * dx1 + a12 * dx2 + h1 * db + a1q * dq2
    t2 = a12 * dx1 + a22 * dx2 + h2 * db + a2q * dq2
    return (b * h1, b * h2), (t1, t2)


def _rotate(dx, dy, phi):
    c, s = jnp.cos(phi), jnp.sin(phi)
    return c * dx + s * dy, -s * dx + c * dy


def _unrotate(a1, a2, phi):
    c, s = jnp.cos(phi), jnp.sin(phi)
    return c * a1 - s * a2, s * a1 + c * a2


class SIE(LensProfile):
    """Singular isothermal ellipsoid, kappa = theta_E / (2 sqrt(q x1² + x2²/q)).

    Fields: ``theta_E`` (arcsec, > 0), ``q`` (minor/major axis ratio in (0, 1]), ``phi``
    (major-axis position angle, rad, CCW from +x), ``center_x``, ``center_y`` (arcsec).
    Same theta_E convention as lenstronomy ``SIE``/``EPL`` (gamma = 2). Exact at q = 1 (SIS).
    The potential is ``psi = (theta - centre) . alpha`` (isothermal, zero at the centre).
    NaN coordinates give NaN; under ``jit`` (traced, unvalidated fields) theta_E <= 0 or
    q <= 0 give NaN (q > 1 is the ellipse of axis ratio 1/q turned by 90 degrees).
    """

    theta_E: float = eqx.field(converter=as_float)
    q: float = eqx.field(converter=as_float)
    phi: float = eqx.field(converter=as_float)
    center_x: float = eqx.field(converter=as_float, default=0.0)
    center_y: float = eqx.field(converter=as_float, default=0.0)

    def __check_init__(self):
        check_range("theta_E", self.theta_E, 0.0, lo_open=True, owner="SIE")
        check_range("q", self.q, 0.0, 1.0, lo_open=True, owner="SIE")
        check_range("phi", self.phi, owner="SIE")
        check_range("center_x", self.center_x, owner="SIE")
        check_range("center_y", self.center_y, owner="SIE")

    def _params(self):
        """(theta_E, q), NaN unless theta_E > 0 and q > 0 (traced fields are unchecked)."""
        valid = (self.theta_E > 0.0) & (self.q > 0.0)
        return nan_unless(valid, self.theta_E, self.q)

    def _local(self, x, y):
        x, y = _broadcast(x, y)
        return _rotate(x - self.center_x, y - self.center_y, self.phi)

    def deflection(self, x: Coord, y: Coord) -> tuple[Field, Field]:
        x1, x2 = self._local(x, y)
        theta_e, q = self._params()
        a1, a2 = sie_deflection_rotated(x1, x2, theta_e * jnp.sqrt(q), q**2)
        return _unrotate(a1, a2, self.phi)

    def potential(self, x: Coord, y: Coord) -> Field:
        x1, x2 = self._local(x, y)
        theta_e, q = self._params()
        a1, a2 = sie_deflection_rotated(x1, x2, theta_e * jnp.sqrt(q), q**2)
        return x1 * a1 + x2 * a2

    def convergence(self, x: Coord, y: Coord) -> Field:
        x1, x2 = self._local(x, y)
        theta_e, q = self._params()
        r2 = q * x1**2 + x2**2 / q
        ok = not_centre(r2)
        return jnp.where(ok, 0.5 * theta_e / jnp.sqrt(jnp.where(ok, r2, 1.0)), jnp.inf)
