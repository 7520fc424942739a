"""Certificates of an optimum: is the point a fit stopped at a local minimum of its loss?

For the loss of an :class:`~jaxcab.fit.optimise.Objective` at ``u`` (unconstrained), in the
whitened coordinates ``z`` of the fit (``u = u_c + T z``; one unit ~ one sigma at the start):
the loss, the gradient norm ``|T^T g|`` and the extreme eigenvalues of the whitened Hessian
``T^T H T`` (by default n autodiff Hessian-vector products; ``hessian="fd"``: central
differences of the compiled gradient, 2 n gradient calls, which on real data, where the
linear amplitude solve leaves round-off of ~1e-8 in the loss, report saddles that are not
there: PSJ1606, ``examples/results/real_quads/hessian_probe.txt``). A point is
*certified* when its loss is finite, its gradient norm is at most ``gtol`` and its Hessian has
no eigenvalue below ``-hess_tol`` (default :data:`HESS_TOL` = 1e-3 in whitened units: the
loss falls by less than 5e-4 per sigma² along any direction; the central differences of the
gradient are good to ~1e-5 there on mocks, and the weak prior lifts directions that are flat in the
likelihood only to ~1e-2 / w for a direction of start curvature w, so tiny negative values
are soft directions, not saddles). Several starts reaching the same loss are the third leg
(``Optimisation.loss``).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from jaxcab.fit.optimise import (
    DEFAULT_GTOL,
    Objective,
    fd_hessian_of,
    hessian_vector_product,
    value_and_grad,
)
from jaxcab.likelihood.problem import CutoutData

#: the most negative whitened Hessian eigenvalue of a certified optimum (module docstring)
HESS_TOL = 1e-3


@dataclasses.dataclass(frozen=True)
class Certificate:
    """The state of a fit at its end (module docstring): ``loss``; ``grad_norm`` (whitened);
    ``hess_min``, ``hess_max`` (extreme eigenvalues of the whitened Hessian; ~1 where the
    start's curvature still holds, << 1 for soft directions); ``gtol``, ``hess_tol`` used;
    ``certified``."""

    loss: float
    grad_norm: float
    hess_min: float
    hess_max: float
    gtol: float = DEFAULT_GTOL
    hess_tol: float = HESS_TOL

    @property
    def positive_definite(self) -> bool:
        """No eigenvalue below ``-hess_tol`` (module docstring)."""
        return bool(self.hess_min > -self.hess_tol)

    @property
    def certified(self) -> bool:
        return bool(np.isfinite(self.loss) and self.grad_norm <= self.gtol
                    and self.positive_definite)


HESSIANS = ("autodiff", "fd")


def certify(objective: Objective, data: CutoutData, u, t_mat=None, *, gtol: float = DEFAULT_GTOL,
            hessian: str = "autodiff", step: float = 1e-4) -> Certificate:
    """The :class:`Certificate` of ``objective`` at ``u`` (n,) on one (non-batched) data set;
    ``t_mat`` (n, n): the fit's whitening (``Optimisation.whiten[0]``), default identity.
    ``hessian``: ``"autodiff"`` or ``"fd"`` (differences of ``step`` in the whitened
    coordinates), see the module docstring."""
    if hessian not in HESSIANS:
        raise ValueError(f"hessian must be one of {HESSIANS}, got {hessian!r}")
    u = jnp.asarray(u, jnp.float64)
    n = u.size
    t = jnp.eye(n) if t_mat is None else jnp.asarray(t_mat, jnp.float64)
    if t.shape != (n, n):
        raise ValueError(f"t_mat must have shape {(n, n)}, got {t.shape}")
    if data.batched:
        raise ValueError("certify takes one data set, not a batch (see fit._inputs.realisation)")
    loss, grad = value_and_grad(objective, u, data)

    if hessian == "autodiff":
        hu = np.array([np.asarray(hessian_vector_product(objective, u, t[:, i], data))
                       for i in range(n)])  # row i: H t_i
        hess = np.asarray(t.T) @ hu.T
        hess = 0.5 * (hess + hess.T)
    else:
        def grad_z(z):
            return t.T @ value_and_grad(objective, u + t @ z, data)[1]

        hess = fd_hessian_of(grad_z, np.zeros(n), step)
    if not np.all(np.isfinite(hess)):
        return Certificate(float(loss), float(jnp.linalg.norm(t.T @ grad)), np.nan, np.nan, gtol)
    w = np.linalg.eigvalsh(hess)
    return Certificate(float(loss), float(jnp.linalg.norm(t.T @ grad)), float(w[0]),
                       float(w[-1]), float(gtol))
