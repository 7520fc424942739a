"""Cartesian shapelets (Hermite-Gaussian basis), in lenstronomy's ``SHAPELETS`` convention.

The basis functions are

    B_(n1,n2)(x, y) = phi_n1((x - center_x) / beta) phi_n2((y - center_y) / beta),
    phi_n(u) = [2^n sqrt(pi) n!]^(-1/2) H_n(u) exp(-u² / 2),

for n1 + n2 <= n_max: (n_max + 1)(n_max + 2) / 2 functions, ordered as lenstronomy's
``ShapeletSet``: by total order N = n1 + n2, and within one N by n1 descending,
(0,0), (1,0), (0,1), (2,0), (1,1), (0,2), (3,0), ... As in lenstronomy's ``ShapeletSet`` (which
drops the 1/beta of Refregier's dimensional basis), the B are dimensionless, so the
coefficients are surface brightnesses (flux / arcsec²) and int B_i B_j dx dy = beta² delta_ij.
Coefficients are therefore interchangeable with lenstronomy's ``amp`` list.

All orders are built at once by the stable three-term recursion of the normalised Hermite
functions, phi_(n+1)(u) = sqrt(2/(n+1)) u phi_n(u) - sqrt(n/(n+1)) phi_(n-1)(u). Unlike
lenstronomy (which zeroes H_n for u >= 5 sqrt(n + 2), on the positive side only, as a guard
for its power-series evaluation), the functions here are evaluated everywhere; beyond that cut
they are below 1e-10.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import as_float, check_range, is_concrete, is_int
from jaxcab.light.base import LightProfile, _broadcast, _check_amplitudes


def shapelet_orders(n_max: int) -> tuple[np.ndarray, np.ndarray]:
    """(n1, n2) of every basis function, in lenstronomy's order (two int arrays, static)."""
    n1 = [n - k for n in range(n_max + 1) for k in range(n + 1)]
    n2 = [k for n in range(n_max + 1) for k in range(n + 1)]
    return np.asarray(n1, dtype=int), np.asarray(n2, dtype=int)


def _hermite_list(u: Array, n_max: int) -> list[Array]:
    """phi_0 ... phi_n_max at u (float64 array) as a list (see :func:`hermite_functions`)."""
    phi = [jnp.pi**-0.25 * jnp.exp(-0.5 * u**2)]
    if n_max >= 1:
        phi.append(np.sqrt(2.0) * u * phi[0])
    for n in range(1, n_max):
        phi.append(np.sqrt(2.0 / (n + 1)) * u * phi[n] - np.sqrt(n / (n + 1)) * phi[n - 1])
    return phi


def hermite_functions(
    u: Float[ArrayLike, "*shape"], n_max: int
) -> Float[Array, " n_orders *shape"]:
    """phi_0 ... phi_n_max at dimensionless u (orthonormal on the real line), stacked on axis 0."""
    return jnp.stack(_hermite_list(jnp.asarray(u, dtype=jnp.float64), n_max))


N_MAX_LIMIT = 100
"""Largest shapelet order accepted (5151 basis functions; the paper uses 5 to 12): a larger
one, from a crafted file say, would allocate without bound."""


def _optional_float(value):
    return None if value is None else as_float(value)


class Shapelets(LightProfile):
    """A set of Cartesian shapelets up to order ``n_max`` (lenstronomy ``SHAPELETS``).

    Fields: ``n_max`` (static int in [0, :data:`N_MAX_LIMIT`]), ``beta`` (arcsec, > 0; the
    Gaussian scale), ``center_x``, ``center_y`` (arcsec), ``coefficients`` (shape
    ``(n_basis,)``, flux / arcsec², in the order of :func:`shapelet_orders`; may be None for
    a profile whose amplitudes are to be solved for: ``basis`` works, ``surface_brightness``
    raises until ``with_amplitudes``). The coefficients are the linear amplitudes
    (``n_linear = n_basis``).
    """

    n_max: int = eqx.field(static=True)
    beta: float = eqx.field(converter=as_float)
    center_x: float = eqx.field(converter=as_float, default=0.0)
    center_y: float = eqx.field(converter=as_float, default=0.0)
    coefficients: Float[Array, " n_basis"] | None = eqx.field(
        converter=_optional_float, default=None
    )

    def __check_init__(self):
        if not is_int(self.n_max):
            raise ValueError(f"Shapelets.n_max must be an int >= 0, got {self.n_max!r}")
        if not 0 <= self.n_max <= N_MAX_LIMIT:
            raise ValueError(f"Shapelets.n_max must be an int in [0, {N_MAX_LIMIT}], got "
                             f"{self.n_max!r}")
        check_range("beta", self.beta, 0.0, lo_open=True, owner="Shapelets")
        check_range("center_x", self.center_x, owner="Shapelets")
        check_range("center_y", self.center_y, owner="Shapelets")
        if self.coefficients is not None:
            if self.coefficients.shape != (self.n_basis,):
                raise ValueError(
                    f"Shapelets.coefficients must have shape ({self.n_basis},) for "
                    f"n_max={self.n_max}, got {self.coefficients.shape}"
                )
            if is_concrete(self.coefficients):
                check_range("coefficients", self.coefficients, owner="Shapelets")

    @property
    def n_basis(self) -> int:
        """Number of basis functions, (n_max + 1)(n_max + 2) / 2."""
        return (self.n_max + 1) * (self.n_max + 2) // 2

    def _hermite_xy(self, x, y):
        x, y = _broadcast(x, y)
        phi_x = hermite_functions((x - self.center_x) / self.beta, self.n_max)
        phi_y = hermite_functions((y - self.center_y) / self.beta, self.n_max)
        return phi_x, phi_y

    def basis(self, x, y):
        x, y = _broadcast(x, y)
        phi_x = _hermite_list((x - self.center_x) / self.beta, self.n_max)
        phi_y = _hermite_list((y - self.center_y) / self.beta, self.n_max)
        # products of the listed functions, not a gather from stacked ones: XLA on CPU fused
        # that gather (and its scatter in reverse mode) badly, 41 ms instead of 6 ms forward
        # and 76 ms instead of 16 ms value+grad on 4 x 168² points at n_max = 5
        n1, n2 = shapelet_orders(self.n_max)
        return jnp.stack([phi_x[i] * phi_y[j] for i, j in zip(n1, n2, strict=True)])

    def surface_brightness(self, x, y):
        if self.coefficients is None:
            raise ValueError(
                "Shapelets.coefficients is None: set them with with_amplitudes() first"
            )
        phi_x, phi_y = self._hermite_xy(x, y)
        n1, n2 = shapelet_orders(self.n_max)
        # Coefficients on the (n1, n2) grid (zero for n1 + n2 > n_max): one contraction.
        grid = jnp.zeros((self.n_max + 1, self.n_max + 1)).at[n1, n2].set(self.coefficients)
        return jnp.einsum("i...,ij,j...->...", phi_x, grid, phi_y)

    @property
    def n_linear(self) -> int:
        return self.n_basis

    @property
    def amplitudes(self):
        if self.coefficients is None:
            raise ValueError("Shapelets.coefficients is None: no amplitudes set")
        return self.coefficients

    def with_amplitudes(self, coeffs):
        coeffs = _check_amplitudes("Shapelets", self.n_basis, coeffs)
        return eqx.tree_at(lambda s: s.coefficients, self, coeffs, is_leaf=lambda v: v is None)
