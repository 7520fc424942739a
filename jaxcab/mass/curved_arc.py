"""Curved Arc Basis (CAB) deflectors (paper §2.3, Eqs. CAB_SIS+MST and CAB_SIE+MST).

Both models expand the lensing field around a reference point theta0 = (x0, y0)::

    alpha(theta) = [alpha_X(theta) - alpha_X(theta0)] / lambda_rad
                   + (1 - 1 / lambda_rad) (theta - theta0) + alpha0,

with alpha_X an SIS (:class:`CurvedArcSIS`) or an SIE (:class:`CurvedArcSIE`) centred on the
centre of curvature theta_c = theta0 - e_rad / s_tan, and alpha0 a constant deflection (the
prismatic degeneracy: it moves the source, not the images' shapes), so alpha(theta0) = alpha0.

Orientation conventions (those of :func:`jaxcab.lensing.curved_arc_quantities`):
e_tan = (cos phi_tan, sin phi_tan) and e_rad = e_tan turned by -pi/2 = (sin phi_tan,
-cos phi_tan), i.e. e_tan is e_rad turned counter-clockwise. ``s_tan`` is signed: the model is
invariant under (phi_tan, s_tan, dtan_lambda_tan) -> (phi_tan + pi, -s_tan, -dtan_lambda_tan)
(both eigenvectors flipped), and s_tan > 0 puts theta_c on the side opposite to e_rad.

Mapping to lenstronomy 1.14.2 (``CURVED_ARC_SIS_MST`` / ``CURVED_ARC_TAN_DIFF``), at alpha0 = 0::

    radial_stretch = lambda_rad, tangential_stretch = lambda_tan,
    curvature = |s_tan|, direction = phi_tan - sgn(s_tan) pi / 2 (the angle of the e_rad that
    points away from theta_c), center_x, center_y = x0, y0,
    dtan_dtan = sgn(s_tan) dtan_lambda_tan / lambda_tan.

:func:`jaxcab.lensing.cab_from_lens` builds either model from the quantities of a lens.

Signs allowed: lambda_rad, lambda_tan and s_tan any non-zero finite value (lambda_tan < 0 for
saddle images, both < 0 for maxima, as lenstronomy's stretches; s_tan of either sign).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import as_float, check_range, is_concrete, not_centre
from jaxcab.mass.base import LensProfile, _broadcast
from jaxcab.mass.sie import (
    _rotate,
    _unrotate,
    dh_ds,
    sie_deflection_rotated,
    sie_inv_r,
    sie_values,
)

Coord = Float[ArrayLike, "*shape"]
Field = Float[Array, "*shape"]

# lenstronomy bounds the SIE ellipticity epsilon = (1 - q²)/(1 + q²) at 0.99999
_EPS_MAX = 0.99999


def _is_zero(t) -> bool:
    return isinstance(t, SymbolicZero)


def _cab_sie_parts(x, y, cx, cy, phi, b, q2, inv, x0, y0, a0x, a0y, alpha0_x, alpha0_y):
    # the operations of _assemble around CurvedArcSIE._alpha_sie, in the same order
    x1, x2 = _rotate(x - cx, y - cy, phi)
    h1, h2, psi, ok, z1, z2 = sie_values(x1, x2, q2)
    ax, ay = _unrotate(b * h1, b * h2, phi)
    out = (
        inv * (ax - a0x) + (1.0 - inv) * (x - x0) + alpha0_x,
        inv * (ay - a0y) + (1.0 - inv) * (y - y0) + alpha0_y,
    )
    return out, (x1, x2, h1, h2, psi, ok, z1, z2, ax, ay)


@jax.custom_jvp
def _cab_sie(x: Field, y: Field, *scalars: Array) -> tuple[Field, Field]:
    """CurvedArcSIE deflection from its derived scalars: the SIE (b, q², major axis at phi,
    centre (cx, cy)), a0 = its deflection at theta0 = (x0, y0), inv = 1/lambda_rad, alpha0.

    ``scalars`` = (cx, cy, phi, b, q2, inv, x0, y0, a0x, a0y, alpha0_x, alpha0_y).
    """
    return _cab_sie_parts(x, y, *scalars)[0]


def _cab_sie_jvp(primals, tangents):
    """Closed-form tangent, only the terms of the tangents that are not symbolic zeros.

    Each scalar tangent meets the points once, so the reverse pass makes one reduction over
    the points per scalar input (not one per scalar of the autodiff graph) and stores few
    per-point arrays; the lensing Hessian (tangents dx, dy only) computes no arctan. With
    J the SIE Jacobian in its frame, isothermality gives J (x2, -x1) = b/psi (x2, -x1).
    """
    x, y, cx, cy, phi, b, q2, inv, x0, y0, a0x, a0y, alpha0_x, alpha0_y = primals
    dx, dy, dcx, dcy, dphi, db, dq2, dinv, dx0, dy0, da0x, da0y, dal_x, dal_y = (
        None if _is_zero(t) else t for t in tangents
    )
    out, (x1, x2, h1, h2, psi, ok, z1, z2, ax, ay) = _cab_sie_parts(*primals)

    def total(*terms):
        """Sum of the terms that are not None (0.0 if none)."""
        kept = [t for t in terms if t is not None]
        return sum(kept[1:], kept[0]) if kept else 0.0

    def neg(t):
        return None if t is None else -t

    t1 = t2 = 0.0  # the SIE's tangent in its own frame
    move = (dx, dy, dcx, dcy) != (None,) * 4
    if move or dq2 is not None:
        inv_r = sie_inv_r(x1, x2, psi, ok)
    if move:
        d1, d2 = _rotate(total(dx, neg(dcx)), total(dy, neg(dcy)), phi)
        bj = b * inv_r
        t1 = t1 + bj * x2 * (x2 * d1 - x1 * d2)
        t2 = t2 + bj * x1 * (x1 * d2 - x2 * d1)
    if dphi is not None:  # d/dphi of R(phi) S(R(-phi) v) = R(phi) [J (x2, -x1) + (-S2, S1)]
        bp = jnp.where(ok, b / psi, 0.0)
        t1 = t1 + (bp * x2 - b * h2) * dphi
        t2 = t2 + (b * h1 - bp * x1) * dphi
    if db is not None:
        t1, t2 = t1 + h1 * db, t2 + h2 * db
    if dq2 is not None:
        s = 1.0 - q2
        half = 0.5 * x1**2 * inv_r
        t1 = t1 + b * (-dh_ds(s, z1, h1) - x1 * half) * dq2
        t2 = t2 + b * (dh_ds(-s, z2, h2) - x2 * half / q2) * dq2
    tx, ty = _unrotate(t1, t2, phi)
    tx, ty = inv * tx, inv * ty
    if dinv is not None:
        tx = tx + dinv * (ax - a0x - (x - x0))
        ty = ty + dinv * (ay - a0y - (y - y0))
    if dx is not None:
        tx = tx + (1.0 - inv) * dx
    if dy is not None:
        ty = ty + (1.0 - inv) * dy
    # the tangents constant over the points, summed before they meet them
    mst = 1.0 - inv
    kx = total(None if dx0 is None else -mst * dx0, None if da0x is None else -inv * da0x, dal_x)
    ky = total(None if dy0 is None else -mst * dy0, None if da0y is None else -inv * da0y, dal_y)
    zero = jnp.zeros_like(out[0])
    return out, (tx + kx + zero, ty + ky + zero)


_cab_sie.defjvp(_cab_sie_jvp, symbolic_zeros=True)


def _check_nonzero(owner: str, name: str, value) -> None:
    check_range(name, value, owner=owner)
    if is_concrete(value) and np.any(np.asarray(value) == 0.0):
        raise ValueError(f"{owner}.{name} must be non-zero and finite, got {value!r}")


def _check_cab(owner: str, m) -> None:
    for name in ("x0", "y0", "phi_tan", "alpha0_x", "alpha0_y"):
        check_range(name, getattr(m, name), owner=owner)
    for name in ("lambda_rad", "lambda_tan", "s_tan"):
        _check_nonzero(owner, name, getattr(m, name))


def _frame(m):
    """e_rad and the offset theta0 - theta_c = e_rad / s_tan of a CAB model."""
    er_x, er_y = jnp.sin(m.phi_tan), -jnp.cos(m.phi_tan)
    return er_x / m.s_tan, er_y / m.s_tan


def _theta_e_sis(m):
    # 2 kappa_SIS(theta0) = theta_E |s_tan| = 1 - lambda_rad/lambda_tan; the paper's
    # s_tan^-1 assumes s_tan > 0
    return (1.0 - m.lambda_rad / m.lambda_tan) / jnp.abs(m.s_tan)


def _assemble(m, x, y, alpha_x_fn):
    """The MST + shift wrapper of both CAB models around ``alpha_x_fn(dx, dy)`` (theta_c frame)."""
    x, y = _broadcast(x, y)
    d0x, d0y = _frame(m)
    cx, cy = m.x0 - d0x, m.y0 - d0y
    ax, ay = alpha_x_fn(x - cx, y - cy)
    a0x, a0y = alpha_x_fn(d0x, d0y)
    inv = 1.0 / m.lambda_rad
    return (
        inv * (ax - a0x) + (1.0 - inv) * (x - m.x0) + m.alpha0_x,
        inv * (ay - a0y) + (1.0 - inv) * (y - m.y0) + m.alpha0_y,
    )


def _assemble_potential(m, x, y, alpha_x_fn):
    """Potential matching lenstronomy's ``function`` at alpha0 = 0 (no constant removed)."""
    x, y = _broadcast(x, y)
    d0x, d0y = _frame(m)
    dx, dy = x - (m.x0 - d0x), y - (m.y0 - d0y)
    ax, ay = alpha_x_fn(dx, dy)
    a0x, a0y = alpha_x_fn(d0x, d0y)
    inv = 1.0 / m.lambda_rad
    tx, ty = x - m.x0, y - m.y0
    psi_x = dx * ax + dy * ay  # isothermal: psi = (theta - theta_c) . alpha
    return (
        inv * (psi_x - a0x * tx - a0y * ty)
        + 0.5 * (1.0 - inv) * (tx**2 + ty**2)
        + m.alpha0_x * tx
        + m.alpha0_y * ty
    )


class CurvedArcSIS(LensProfile):
    """CAB SIS + MST model (paper Eq. CAB_SIS+MST) with a constant deflection shift alpha0.

    Fields: ``x0``, ``y0`` (arcsec) the expansion point; ``lambda_rad``, ``lambda_tan`` the
    signed radial/tangential stretches (non-zero); ``s_tan`` the signed tangential curvature
    (1/arcsec, non-zero); ``phi_tan`` the angle of e_tan (rad, CCW from +x); ``alpha0_x``,
    ``alpha0_y`` (arcsec) the deflection at theta0. The SIS has Einstein radius
    theta_E = (1 - lambda_rad/lambda_tan) / |s_tan| (negative when lambda_rad/lambda_tan > 1).
    See the module docstring for the mapping to lenstronomy ``CURVED_ARC_SIS_MST``.
    """

    x0: float = eqx.field(converter=as_float)
    y0: float = eqx.field(converter=as_float)
    lambda_rad: float = eqx.field(converter=as_float)
    lambda_tan: float = eqx.field(converter=as_float)
    s_tan: float = eqx.field(converter=as_float)
    phi_tan: float = eqx.field(converter=as_float)
    alpha0_x: float = eqx.field(converter=as_float, default=0.0)
    alpha0_y: float = eqx.field(converter=as_float, default=0.0)

    def __check_init__(self):
        _check_cab("CurvedArcSIS", self)

    def _alpha_sis(self, dx, dy):
        r2 = dx**2 + dy**2
        ok = not_centre(r2)
        r = jnp.sqrt(jnp.where(ok, r2, 1.0))
        te = _theta_e_sis(self)
        return jnp.where(ok, te * dx / r, 0.0), jnp.where(ok, te * dy / r, 0.0)

    def deflection(self, x: Coord, y: Coord) -> tuple[Field, Field]:
        return _assemble(self, x, y, self._alpha_sis)

    def potential(self, x: Coord, y: Coord) -> Field:
        return _assemble_potential(self, x, y, self._alpha_sis)


class CurvedArcSIE(LensProfile):
    """CAB SIE + MST model (paper Eqs. CAB_SIE+MST, CAB_SIE+MST_params) with a shift alpha0.

    Fields as :class:`CurvedArcSIS` plus ``dtan_lambda_tan`` = d lambda_tan / d e_tan at
    theta0 (1/arcsec). The SIE (centre theta_c) has, with the signed ellipticity
    ``eps = dtan_lambda_tan / (s_tan lambda_tan (1 - lambda_tan/lambda_rad))`` clipped to
    +-0.99999 (as lenstronomy), axis ratio ``q² = (1 - eps)/(1 + eps)``, major axis at
    ``phi_tan + pi/4`` and theta_E = theta_E_SIS sqrt((1 + q²)/(2q)).

    The sgn() of the paper's phi_SIE is absorbed into eps: for eps < 0, q > 1, which is the
    SIE of axis ratio 1/q with its major axis turned by pi/2, i.e. phi_tan - pi/4. The SIE is
    written as an analytic function of q² across q = 1, so the model is smooth (values and
    gradients) through dtan_lambda_tan = 0, where it is exactly :class:`CurvedArcSIS`. This
    orientation reproduces dtan_lambda_tan at theta0 and equals lenstronomy's
    ``direction +- pi/4`` (sign of dtan_dtan) whenever 1/lambda_tan <= 1/lambda_rad (always
    true for quantities measured on a lens, see :func:`~jaxcab.lensing.curved_arc_quantities`).
    At lambda_tan = lambda_rad the SIE vanishes (theta_E = 0) and eps is set to 0.
    """

    x0: float = eqx.field(converter=as_float)
    y0: float = eqx.field(converter=as_float)
    lambda_rad: float = eqx.field(converter=as_float)
    lambda_tan: float = eqx.field(converter=as_float)
    s_tan: float = eqx.field(converter=as_float)
    phi_tan: float = eqx.field(converter=as_float)
    dtan_lambda_tan: float = eqx.field(converter=as_float)
    alpha0_x: float = eqx.field(converter=as_float, default=0.0)
    alpha0_y: float = eqx.field(converter=as_float, default=0.0)

    def __check_init__(self):
        _check_cab("CurvedArcSIE", self)
        check_range("dtan_lambda_tan", self.dtan_lambda_tan, owner="CurvedArcSIE")

    @property
    def epsilon(self) -> Array:
        """Signed SIE ellipticity (1 - q²)/(1 + q²) (dimensionless, |eps| <= 0.99999)."""
        den = self.s_tan * self.lambda_tan * (1.0 - self.lambda_tan / self.lambda_rad)
        ok = den != 0.0
        eps = jnp.where(ok, self.dtan_lambda_tan / jnp.where(ok, den, 1.0), 0.0)
        return jnp.clip(eps, -_EPS_MAX, _EPS_MAX)

    def sie_parameters(self) -> tuple[Array, Array, Array, Array, Array]:
        """(theta_E, q, phi, center_x, center_y) of the SIE as lenstronomy writes it (q <= 1).

        theta_E may be negative (when lambda_rad/lambda_tan > 1).
        """
        eps = self.epsilon
        q = jnp.sqrt((1.0 - jnp.abs(eps)) / (1.0 + jnp.abs(eps)))
        phi = self.phi_tan + jnp.where(eps < 0.0, -0.25 * jnp.pi, 0.25 * jnp.pi)
        theta_e = _theta_e_sis(self) * jnp.sqrt((1.0 + q**2) / (2.0 * q))
        d0x, d0y = _frame(self)
        return theta_e, q, phi, self.x0 - d0x, self.y0 - d0y

    def _sie(self):
        """(phi, b, q²) of the SIE in the form of ``sie_deflection_rotated``."""
        eps = self.epsilon
        b = _theta_e_sis(self) / jnp.sqrt(1.0 + eps)  # = theta_E sqrt(q)
        return self.phi_tan + 0.25 * jnp.pi, b, (1.0 - eps) / (1.0 + eps)

    def _alpha_sie(self, dx, dy):
        phi, b, q2 = self._sie()
        x1, x2 = _rotate(dx, dy, phi)
        a1, a2 = sie_deflection_rotated(x1, x2, b, q2)
        return _unrotate(a1, a2, phi)

    def deflection(self, x: Coord, y: Coord) -> tuple[Field, Field]:
        # = _assemble(self, x, y, self._alpha_sie), with a closed-form JVP
        x, y = _broadcast(x, y)
        d0x, d0y = _frame(self)
        a0x, a0y = self._alpha_sie(d0x, d0y)
        shift = (self.x0, self.y0, a0x, a0y, self.alpha0_x, self.alpha0_y)
        return _cab_sie(
            x, y, self.x0 - d0x, self.y0 - d0y, *self._sie(), 1.0 / self.lambda_rad, *shift
        )

    def potential(self, x: Coord, y: Coord) -> Field:
        return _assemble_potential(self, x, y, self._alpha_sie)
