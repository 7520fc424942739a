"""Uniform mass sheet."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from jaxcab._checks import as_float, check_range
from jaxcab.mass.base import LensProfile, _broadcast


class ConvergenceSheet(LensProfile):
    """Uniform convergence ``kappa`` (the mass-sheet), psi = kappa (x² + y²) / 2."""

    kappa: float = eqx.field(converter=as_float)

    def __check_init__(self):
        check_range("kappa", self.kappa, owner="ConvergenceSheet")

    def deflection(self, x, y):
        x, y = _broadcast(x, y)
        return self.kappa * x, self.kappa * y

    def potential(self, x, y):
        x, y = _broadcast(x, y)
        return 0.5 * self.kappa * (x**2 + y**2)

    def convergence(self, x, y):
        x, _ = _broadcast(x, y)
        return jnp.full_like(x, self.kappa)
