"""External shear (the paper's psi_ext)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import ArrayLike

from jaxcab._checks import as_float, check_range
from jaxcab.mass.base import LensProfile, _broadcast
from jaxcab.mass.epl import _modulus_angle


class Shear(LensProfile):
    """External shear, psi = gamma/2 [(x² - y²) cos 2phi + 2 x y sin 2phi].

    Fields: ``gamma`` (>= 0, dimensionless), ``phi`` (rad, CCW from +x). Centred on the origin
    (a shift of the expansion point only adds a constant deflection and potential terms).
    """

    gamma: float = eqx.field(converter=as_float)
    phi: float = eqx.field(converter=as_float)

    def __check_init__(self):
        check_range("gamma", self.gamma, 0.0, owner="Shear")
        check_range("phi", self.phi, owner="Shear")

    @classmethod
    def from_components(cls, gamma1: ArrayLike, gamma2: ArrayLike) -> Shear:
        """The shear with lenstronomy's components ``(gamma1, gamma2)`` = gamma (cos 2phi,
        sin 2phi): gamma = |gamma1 + i gamma2|, phi = arg(gamma1 + i gamma2) / 2.
        Traceable (jit, grad, vmap; finite gradients at zero shear)."""
        gamma, phi = _modulus_angle(gamma1, gamma2)
        return cls(gamma, phi)

    @property
    def gamma1(self):
        return self.gamma * jnp.cos(2.0 * self.phi)

    @property
    def gamma2(self):
        return self.gamma * jnp.sin(2.0 * self.phi)

    def deflection(self, x, y):
        x, y = _broadcast(x, y)
        g1, g2 = self.gamma1, self.gamma2
        return g1 * x + g2 * y, g2 * x - g1 * y

    def potential(self, x, y):
        x, y = _broadcast(x, y)
        g1, g2 = self.gamma1, self.gamma2
        return 0.5 * g1 * (x**2 - y**2) + g2 * x * y

    def convergence(self, x, y):
        x, _ = _broadcast(x, y)
        return jnp.zeros_like(x)
