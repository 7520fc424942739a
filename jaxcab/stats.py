"""Log flux ratios and the statistics of flux-ratio predictions.

Conventions (paper Eq. log_mag_log_FR): natural logarithms, M_i = ln|mu_i| and
F_ij = M_i - M_j, collected in the order :data:`PAIRS` = (0,1), (0,2), (0,3), (1,2), (1,3), (2,3).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

PAIRS: tuple[tuple[int, int], ...] = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
"""The six image pairs (i, j) of the flux-ratio vector [F01, F02, F03, F12, F13, F23]."""

PAIR_LABELS: tuple[str, ...] = tuple(f"F{i}{j}" for i, j in PAIRS)

_I = np.array([i for i, _ in PAIRS])
_J = np.array([j for _, j in PAIRS])


def log_flux_ratios(fluxes: Float[ArrayLike, "*batch 4"]) -> Float[Array, "*batch 6"]:
    """[F01, F02, F03, F12, F13, F23] from four magnifications or fluxes (signs ignored)."""
    f = jnp.asarray(fluxes, dtype=jnp.float64)
    if f.shape[-1:] != (4,):
        raise ValueError(f"need 4 magnifications/fluxes on the last axis, got shape {f.shape}")
    m = jnp.log(jnp.abs(f))
    return m[..., _I] - m[..., _J]
