"""Weighted least squares for the linear amplitudes: Jacobi-scaled normal equations, ridge,
Cholesky.

For columns ``A`` (``(n_lin, P)``, the flattened design matrix), data ``d`` and weights
``w = mask / C_D`` (``P``), the amplitudes minimise ``sum w (A^T a - d)²``; they solve the
normal equations ``M a = b`` with ``M = A W A^T``, ``b = A W d``. How it is solved:

1. Jacobi scaling: ``D = diag(M)`` (the weighted squared norm of each column) and
   ``S = D^(-1/2)``, so ``M_s = S M S`` has a unit diagonal. The columns of a Sérsic +
   shapelets + point-source model differ in scale by orders of magnitude (a unit shapelet
   gives ~d² per pixel, a unit point source up to ~0.2); the scaling removes that part of the
   condition number at no cost, so what remains is the true near-degeneracy of the columns.
2. Ridge: ``M_s + ridge * I`` with ``ridge = 1e-12`` by default (relative to the unit
   diagonal). It bounds the condition number of what Cholesky factors by ``~n_lin / ridge``,
   so the factorisation and its derivatives stay finite for (nearly) collinear columns,
   while it changes the solution of a well-posed system only by a relative ``~ridge *
   cond(M_s)``: 2e-8 on the amplitudes of a noiseless Sérsic + n_max = 5 shapelets + 4 point
   sources mock at cond ~3e3 (1.7e-11 without ridge; tests/test_likelihood).
3. Cholesky factorisation and two triangular solves; ``a = S c``. All differentiable.

Degenerate columns: a column whose weighted squared norm is below ``degenerate_tol`` (1e-20)
times the largest one (e.g. a point source outside every cutout: its PSF tail in the cutouts
is < 1e-10 of a point source inside) gets ``S = 0`` and a unit diagonal: its row and column of
``M_s`` are decoupled, so its amplitude is exactly 0, the others are solved without it,
nothing is NaN (also with ``ridge = 0``), and it is flagged (``degenerate``). Columns that are
nearly but not exactly collinear are what the ridge is for; they show up in the condition
number. lenstronomy instead returns all-zero amplitudes when
``cond(M) > 5 / eps`` (``de_lens._cond_inv``), which also discards the well-determined ones.

``log_det_M``: ``log det M`` over the non-degenerate columns, ``sum log D + log det M_s``
(with the ridge, negligible there), for the analytic marginalisation of the amplitudes.
``condition_number``: of ``M_s`` without the ridge over the non-degenerate columns, from its
eigenvalues (not differentiated).
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.scipy.linalg import cho_solve
from jaxtyping import Array, Bool, Float

#: default ridge added to the unit diagonal of the Jacobi-scaled normal matrix
DEFAULT_RIDGE = 1e-12
#: a column is degenerate if its weighted squared norm is below this fraction of the largest
DEFAULT_DEGENERATE_TOL = 1e-20


class LinearSolution(eqx.Module):
    """Amplitudes ``(n_lin,)``, ``log det M``, the condition number of the Jacobi-scaled
    normal matrix, and the degenerate (dropped, amplitude 0) columns ``(n_lin,)``."""

    amplitudes: Float[Array, " n_lin"]
    log_det_M: Float[Array, ""]
    condition_number: Float[Array, ""]
    degenerate: Bool[Array, " n_lin"]


def solve_weighted(
    columns: Float[Array, "n_lin P"],
    data: Float[Array, " P"],
    weights: Float[Array, " P"],
    *,
    ridge: float = DEFAULT_RIDGE,
    degenerate_tol: float = DEFAULT_DEGENERATE_TOL,
) -> LinearSolution:
    """Minimise ``sum weights (columns^T a - data)²`` over ``a`` (see the module docstring).
    ``weights >= 0`` (0 on masked pixels). Differentiable in ``columns``, ``data``,
    ``weights``; jit- and vmap-able."""
    aw = columns * weights
    m = aw @ columns.T
    b = aw @ data
    diag = jnp.diag(m)
    ok = diag > degenerate_tol * jnp.max(diag)
    scale = jnp.where(ok, 1.0 / jnp.sqrt(jnp.where(ok, diag, 1.0)), 0.0)
    m_s = scale[:, None] * m * scale[None, :]
    # ridge on the kept columns; a dropped column becomes a decoupled unit row (amplitude 0)
    chol = jnp.linalg.cholesky(m_s + jnp.diag(jnp.where(ok, ridge, 1.0)))
    c = cho_solve((chol, True), scale * b)
    log_det = jnp.sum(
        jnp.where(ok, 2.0 * jnp.log(jnp.diag(chol)) + jnp.log(jnp.where(ok, diag, 1.0)), 0.0)
    )
    # condition number of the scaled matrix without the ridge (dropped columns: unit blocks)
    m_c = jax.lax.stop_gradient(m_s + jnp.diag(jnp.where(ok, 0.0, 1.0)))
    eig = jnp.linalg.eigvalsh(m_c)
    cond = jnp.where(eig[0] > 0.0, eig[-1] / jnp.where(eig[0] > 0.0, eig[0], 1.0), jnp.inf)
    return LinearSolution(scale * c, log_det, cond, ~ok)
