"""Lensing quantities of any lens, as free functions taking the lens as their first argument.

Conventions: angles in arcsec; ``hessian`` returns ``(f_xx, f_xy, f_yx, f_yy)`` with
``f_ij = d alpha_i / d theta_j`` (symmetric for a potential lens); the lensing Jacobian is
``A = 1 - H`` and the magnification ``mu = 1 / det A`` (signed: negative for saddle images).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxcab.mass.base import LensProfile, _broadcast, _hessian_by_autodiff

Coord = Float[ArrayLike, "*shape"]
Field = Float[Array, "*shape"]


def ray_shoot(lens: LensProfile, x: Coord, y: Coord) -> tuple[Field, Field]:
    """Source-plane position beta = theta - alpha(theta) (arcsec)."""
    x, y = _broadcast(x, y)
    ax, ay = lens.deflection(x, y)
    return x - ax, y - ay


def hessian(lens: LensProfile, x: Coord, y: Coord) -> tuple[Field, Field, Field, Field]:
    """Hessian of the potential (f_xx, f_xy, f_yx, f_yy) = d alpha_i / d theta_j, by autodiff."""
    return _hessian_by_autodiff(lens, x, y)


def jacobian(lens: LensProfile, x: Coord, y: Coord) -> Float[Array, "*shape 2 2"]:
    """Lensing Jacobian A_ij = delta_ij - d alpha_i / d theta_j, shape (*shape, 2, 2)."""
    f_xx, f_xy, f_yx, f_yy = hessian(lens, x, y)
    row0 = jnp.stack([1.0 - f_xx, -f_xy], axis=-1)
    row1 = jnp.stack([-f_yx, 1.0 - f_yy], axis=-1)
    return jnp.stack([row0, row1], axis=-2)


def magnification(lens: LensProfile, x: Coord, y: Coord) -> Field:
    """Signed point-source magnification mu = 1 / det(A)."""
    f_xx, f_xy, f_yx, f_yy = hessian(lens, x, y)
    det = (1.0 - f_xx) * (1.0 - f_yy) - f_xy * f_yx
    return 1.0 / det


def convergence(lens: LensProfile, x: Coord, y: Coord) -> Field:
    """kappa = (f_xx + f_yy) / 2 from the autodiff Hessian (see also ``lens.convergence``)."""
    f_xx, _, _, f_yy = hessian(lens, x, y)
    return 0.5 * (f_xx + f_yy)


def shear(lens: LensProfile, x: Coord, y: Coord) -> tuple[Field, Field]:
    """Shear components (gamma_1, gamma_2) = ((f_xx - f_yy) / 2, f_xy)."""
    f_xx, f_xy, f_yx, f_yy = hessian(lens, x, y)
    return 0.5 * (f_xx - f_yy), 0.5 * (f_xy + f_yx)
