"""A uniform surface brightness: the flat sky (background) term of real images.

``Uniform(amp)`` has surface brightness ``amp`` (flux / arcsec²) everywhere, lenstronomy's
``UNIFORM`` light profile. Its one linear amplitude is solved with the others; in the cutout
likelihood it is an unlensed lens-light component (the residual sky level left by a
background subtraction, or the flat wing of an extended lens galaxy in a small cutout).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxcab.light.base import SingleAmplitudeLight, _broadcast


class Uniform(SingleAmplitudeLight):
    """Constant surface brightness ``amp`` (flux / arcsec²; may be negative: a sky level
    below the subtracted one)."""

    amp: Float[ArrayLike, ""] = 1.0

    def _unit(self, x, y) -> Float[Array, "*shape"]:
        x, _ = _broadcast(x, y)
        return jnp.ones_like(x)
