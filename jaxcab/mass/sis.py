"""Singular isothermal sphere, optionally with a core."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from jaxcab._checks import as_float, check_core, check_range, not_centre
from jaxcab.mass.base import LensProfile, _broadcast


class SIS(LensProfile):
    """Isothermal sphere, kappa = theta_E / (2 sqrt(r² + core²)).

    Fields: ``theta_E`` (arcsec, > 0), ``center_x``, ``center_y`` (arcsec); ``core``
    (static, keyword-only, arcsec, >= 0; default 0: the singular sphere, lenstronomy's
    ``SIS``; > 0: lenstronomy's ``NIE`` with e1 = e2 = 0 and ``s_scale = core``, up to the
    potential's constant, here chosen so that potential(centre) = 0).

    Without a core the deflection at the centre is set to 0 (its limit is direction
    dependent); values and gradients stay finite there, but d(deflection)/d(centre) diverges
    as 1/r. A core much smaller than a pixel keeps the profile's observables and makes it
    smooth: a fit whose centre sits on a pixel centre then has a gradient.
    """

    theta_E: float = eqx.field(converter=as_float)
    center_x: float = eqx.field(converter=as_float, default=0.0)
    center_y: float = eqx.field(converter=as_float, default=0.0)
    core: float = eqx.field(static=True, default=0.0, kw_only=True)

    def __check_init__(self):
        check_range("theta_E", self.theta_E, 0.0, lo_open=True, owner="SIS")
        check_range("center_x", self.center_x, owner="SIS")
        check_range("center_y", self.center_y, owner="SIS")
        check_core("SIS", self.core)

    def _offsets(self, x, y):
        x, y = _broadcast(x, y)
        return x - self.center_x, y - self.center_y

    def _r(self, x, y):
        dx, dy = self._offsets(x, y)
        r2 = dx**2 + dy**2
        ok = not_centre(r2)
        r = jnp.sqrt(jnp.where(ok, r2, 1.0))
        return dx, dy, r, ok

    def _cored(self, x, y):
        dx, dy = self._offsets(x, y)
        return dx, dy, jnp.sqrt(dx**2 + dy**2 + self.core**2)

    def deflection(self, x, y):
        if self.core:
            dx, dy, rc = self._cored(x, y)
            f = self.theta_E / (rc + self.core)  # (rc - s) / r², stable at r = 0
            return f * dx, f * dy
        dx, dy, r, ok = self._r(x, y)
        return (
            jnp.where(ok, self.theta_E * dx / r, 0.0),
            jnp.where(ok, self.theta_E * dy / r, 0.0),
        )

    def potential(self, x, y):
        if self.core:
            s = self.core
            _, _, rc = self._cored(x, y)
            return self.theta_E * (rc - s - s * jnp.log((s + rc) / (2.0 * s)))
        _, _, r, ok = self._r(x, y)
        return jnp.where(ok, self.theta_E * r, 0.0)

    def convergence(self, x, y):
        if self.core:
            _, _, rc = self._cored(x, y)
            return 0.5 * self.theta_E / rc
        _, _, r, ok = self._r(x, y)
        return jnp.where(ok, 0.5 * self.theta_E / r, jnp.inf)
