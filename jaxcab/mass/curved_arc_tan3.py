"""CAB SIE + MST deflector with free 2nd and 3rd tangential derivatives of lambda_tan.

:class:`CurvedArcTan3` is :class:`~jaxcab.mass.curved_arc.CurvedArcSIE` (same fields and
conventions) plus one isothermal term centred at theta_c, inside the MST bracket::

    alpha(theta) = alpha_SIE-CAB(theta) + [alpha_x(theta) - alpha_x(theta0)] / lambda_rad.

With polar coordinates (r, u) about theta_c, u counter-clockwise from
e_r0 = (theta0 - theta_c) / R0, R0 = 1/|s_tan| (so e_u(theta0) = sgn(s_tan) e_tan)::

    psi_x = r G_x(u),   alpha_x = G_x(u) e_r + G_x'(u) e_u,   kappa_x = K_x(u) / r,
    K_x(u) = k2 sin²(u)/2 + (k3/12) (sin 2u / 2 - sin 4u / 4)        (G_x'' + G_x = 2 K_x)
    G_x(u) = k2 (1/2 + cos 2u / 6) + k3 (-sin 2u / 36 + sin 4u / 360)

(k2 in arcsec, k3 in arcsec). An isothermal potential about theta_c has a Hessian diag(0,
2K/r) in the polar basis, so the Jacobian of the model is A = diag(1, 1 - 2K/r) / lambda_rad
with K = K_SIE + K_x: the eigenvectors stay radial/tangential, the radial stretch is
lambda_rad everywhere, and on the circle r = R0, 1/lambda_tan = (1 - 2K(u)/R0) / lambda_rad.
K_x, K_x' vanish at u = 0, so alpha(theta0) = alpha0 and lambda_rad, lambda_tan, s_tan,
phi_tan, dtan_lambda_tan at theta0 are those of the SIE part; K_x''(0) = k2, K_x'''(0) = k3.

``d2tan_lambda_tan`` (1/arcsec²) and ``d3tan_lambda_tan`` (1/arcsec³) are the excess, over
CurvedArcSIE with the same other fields, of d² lambda_tan/dt² and d³ lambda_tan/dt³ at theta0
along that circle, t the arc length increasing along e_tan (t = sgn(s_tan) R0 u). With
L = 1/lambda_tan, L0 = 1/lambda_tan(theta0), L0' = -dtan_lambda_tan / lambda_tan² and
d/dt = sgn(s_tan)/R0 d/du, the excess dL'' = -d2 L0² and dL''' = -d3 L0² + 6 L0' dL''/L0
give k2 = -dL'' lambda_rad R0³ / 2 and k3 = -sgn(s_tan) dL''' lambda_rad R0⁴ / 2.
At d2 = d3 = 0 the model is exactly CurvedArcSIE. There is no lenstronomy equivalent.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import as_float, check_range, not_centre
from jaxcab.mass.base import LensProfile, _broadcast
from jaxcab.mass.curved_arc import CurvedArcSIE, _check_cab, _frame

Coord = Float[ArrayLike, "*shape"]
Field = Float[Array, "*shape"]


def _g_terms(c, s, k2, k3):
    """(G_x, G_x') at the angle u with cos u = c, sin u = s."""
    c2, s2 = c * c - s * s, 2.0 * s * c
    c4, s4 = c2 * c2 - s2 * s2, 2.0 * s2 * c2
    g = k2 * (0.5 + c2 / 6.0) + k3 * (-s2 / 36.0 + s4 / 360.0)
    dg = -k2 * s2 / 3.0 + k3 * (-c2 / 18.0 + c4 / 90.0)
    return g, dg


class CurvedArcTan3(LensProfile):
    """CurvedArcSIE plus an isothermal term setting the 2nd and 3rd derivatives of lambda_tan
    along the arc (module docstring).

    Fields as :class:`~jaxcab.mass.curved_arc.CurvedArcSIE` plus ``d2tan_lambda_tan``
    (1/arcsec²) and ``d3tan_lambda_tan`` (1/arcsec³), the excess over CurvedArcSIE's own
    values along the circle of radius 1/|s_tan| about theta_c through theta0 (default 0:
    exactly CurvedArcSIE).
    """

    x0: float = eqx.field(converter=as_float)
    y0: float = eqx.field(converter=as_float)
    lambda_rad: float = eqx.field(converter=as_float)
    lambda_tan: float = eqx.field(converter=as_float)
    s_tan: float = eqx.field(converter=as_float)
    phi_tan: float = eqx.field(converter=as_float)
    dtan_lambda_tan: float = eqx.field(converter=as_float)
    d2tan_lambda_tan: float = eqx.field(converter=as_float, default=0.0)
    d3tan_lambda_tan: float = eqx.field(converter=as_float, default=0.0)
    alpha0_x: float = eqx.field(converter=as_float, default=0.0)
    alpha0_y: float = eqx.field(converter=as_float, default=0.0)

    def __check_init__(self):
        _check_cab("CurvedArcTan3", self)
        for name in ("dtan_lambda_tan", "d2tan_lambda_tan", "d3tan_lambda_tan"):
            check_range(name, getattr(self, name), owner="CurvedArcTan3")

    @property
    def sie(self) -> CurvedArcSIE:
        """The CurvedArcSIE with the shared fields (this model at d2 = d3 = 0)."""
        return CurvedArcSIE(self.x0, self.y0, self.lambda_rad, self.lambda_tan, self.s_tan,
                            self.phi_tan, self.dtan_lambda_tan, self.alpha0_x, self.alpha0_y)

    def k_coefficients(self) -> tuple[Array, Array]:
        """(k2, k3) (arcsec) of K_x = r kappa_x from d2tan_lambda_tan, d3tan_lambda_tan."""
        sigma = jnp.sign(self.s_tan)
        r0 = 1.0 / jnp.abs(self.s_tan)
        l0 = 1.0 / self.lambda_tan
        dl1 = -self.dtan_lambda_tan * l0**2
        dl2 = -self.d2tan_lambda_tan * l0**2
        dl3 = -self.d3tan_lambda_tan * l0**2 + 6.0 * dl1 * dl2 / l0
        k2 = -0.5 * dl2 * self.lambda_rad * r0**3
        k3 = -0.5 * sigma * dl3 * self.lambda_rad * r0**4
        return k2, k3

    def _extra(self, x, y):
        """(theta - theta_c, e_r0, k2, k3, r, cos u, sin u, ok) of the extra term at the points."""
        d0x, d0y = _frame(self)
        r0 = 1.0 / jnp.abs(self.s_tan)
        e0x, e0y = d0x / r0, d0y / r0
        dx, dy = x - (self.x0 - d0x), y - (self.y0 - d0y)
        r2 = dx**2 + dy**2
        ok = not_centre(r2)
        r = jnp.sqrt(jnp.where(ok, r2, 1.0))
        c = (e0x * dx + e0y * dy) / r
        s = (e0x * dy - e0y * dx) / r
        k2, k3 = self.k_coefficients()
        return dx, dy, e0x, e0y, k2, k3, r, c, s, ok

    def _alpha_extra(self, x, y):
        """[alpha_x(theta) - alpha_x(theta0)] / lambda_rad and the parts of the potential."""
        dx, dy, e0x, e0y, k2, k3, r, c, s, ok = self._extra(x, y)
        g, dg = _g_terms(c, s, k2, k3)
        erx, ery = dx / r, dy / r
        ax = jnp.where(ok, g * erx - dg * ery, 0.0)
        ay = jnp.where(ok, g * ery + dg * erx, 0.0)
        g0, dg0 = _g_terms(1.0, 0.0, k2, k3)
        a0x, a0y = g0 * e0x - dg0 * e0y, g0 * e0y + dg0 * e0x
        inv = 1.0 / self.lambda_rad
        psi = jnp.where(ok, r * g, 0.0)
        return inv * (ax - a0x), inv * (ay - a0y), inv, psi, a0x, a0y

    def deflection(self, x: Coord, y: Coord) -> tuple[Field, Field]:
        x, y = _broadcast(x, y)
        bx, by = self.sie.deflection(x, y)
        ex, ey = self._alpha_extra(x, y)[:2]
        return bx + ex, by + ey

    def potential(self, x: Coord, y: Coord) -> Field:
        x, y = _broadcast(x, y)
        _, _, inv, psi, a0x, a0y = self._alpha_extra(x, y)
        extra = inv * (psi - a0x * (x - self.x0) - a0y * (y - self.y0))
        return self.sie.potential(x, y) + extra
