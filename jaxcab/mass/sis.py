"""Singular isothermal sphere."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from jaxcab._checks import as_float, check_range, not_centre
from jaxcab.mass.base import LensProfile, _broadcast


class SIS(LensProfile):
    """Singular isothermal sphere, kappa = theta_E / (2 r).

    Fields: ``theta_E`` (arcsec, > 0), ``center_x``, ``center_y`` (arcsec).
    At the centre the deflection is set to 0 (its limit is direction dependent); values and
    gradients stay finite there.
    """

    theta_E: float = eqx.field(converter=as_float)
    center_x: float = eqx.field(converter=as_float, default=0.0)
    center_y: float = eqx.field(converter=as_float, default=0.0)

    def __check_init__(self):
        check_range("theta_E", self.theta_E, 0.0, lo_open=True, owner="SIS")
        check_range("center_x", self.center_x, owner="SIS")
        check_range("center_y", self.center_y, owner="SIS")

    def _r(self, x, y):
        x, y = _broadcast(x, y)
        dx, dy = x - self.center_x, y - self.center_y
        r2 = dx**2 + dy**2
        ok = not_centre(r2)
        r = jnp.sqrt(jnp.where(ok, r2, 1.0))
        return dx, dy, r, ok

    def deflection(self, x, y):
        dx, dy, r, ok = self._r(x, y)
        return (
            jnp.where(ok, self.theta_E * dx / r, 0.0),
            jnp.where(ok, self.theta_E * dy / r, 0.0),
        )

    def potential(self, x, y):
        _, _, r, ok = self._r(x, y)
        return jnp.where(ok, self.theta_E * r, 0.0)

    def convergence(self, x, y):
        _, _, r, ok = self._r(x, y)
        return jnp.where(ok, 0.5 * self.theta_E / r, jnp.inf)
