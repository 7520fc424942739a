"""The quasar images as free image-plane point sources.

Following the paper (§3.2.1), each quasar image has its own free position and free flux: the
point sources are never tied to a lens model (the lens enters only through an image-position
term of the likelihood). A point source has no surface brightness function (it is a delta
function); it is rendered directly through the PSF, exactly integrated over each pixel
(:func:`jaxcab.imaging.psf.point_source_basis`).

``PointSources`` has the amplitude interface of the light profiles (``n_linear``,
``amplitudes``, ``with_amplitudes``) so the linear solve can treat the image fluxes as
linear amplitudes; its ``basis`` takes the PSF and the pixel grid instead of coordinates.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import as_float, check_finite
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.psf import GaussianPSF, point_source_basis, point_source_image


class PointSources(eqx.Module):
    """``n`` point sources at image-plane positions ``(x[k], y[k])`` (arcsec) with fluxes
    ``amp[k]`` (flux summed over pixels, the image units, e.g. counts/s); 1-D arrays of
    equal length ``n >= 1``. Amplitudes may be negative (an unconstrained linear solve)."""

    x: Float[Array, " n"] = eqx.field(converter=as_float)
    y: Float[Array, " n"] = eqx.field(converter=as_float)
    amp: Float[Array, " n"] = eqx.field(converter=as_float)

    def __check_init__(self):
        shapes = {name: np.shape(getattr(self, name)) for name in ("x", "y", "amp")}
        if len(set(shapes.values())) != 1 or len(shapes["x"]) != 1 or shapes["x"][0] < 1:
            raise ValueError(
                f"PointSources.x, .y, .amp must be 1-D arrays of one length >= 1, "
                f"got shapes {shapes}"
            )
        check_finite("PointSources", x=self.x, y=self.y, amp=self.amp)

    @property
    def n_linear(self) -> int:
        """Number of point sources (= linear amplitudes); a static int."""
        return int(np.shape(self.x)[0])

    @property
    def amplitudes(self) -> Float[Array, " n"]:
        return self.amp

    def with_amplitudes(self, coeffs: Float[ArrayLike, " n"]) -> PointSources:
        """A copy with ``amp`` replaced by ``coeffs`` (shape ``(n,)``)."""
        coeffs = jnp.asarray(coeffs, dtype=jnp.float64)
        if coeffs.shape != (self.n_linear,):
            raise ValueError(
                f"PointSources.with_amplitudes needs {self.n_linear} amplitudes, "
                f"got shape {coeffs.shape}"
            )
        return eqx.tree_at(lambda p: p.amp, self, coeffs)

    def basis(self, psf: GaussianPSF, grid: PixelGrid) -> Float[Array, "n ny nx"]:
        """Each source at unit flux rendered on ``grid`` through ``psf``: ``(n, ny, nx)``."""
        return point_source_basis(psf, grid, self.x, self.y)

    def image(self, psf: GaussianPSF, grid: PixelGrid) -> Float[Array, "ny nx"]:
        """All sources at their fluxes, rendered on ``grid`` through ``psf``: ``(ny, nx)``."""
        return point_source_image(psf, grid, self.x, self.y, self.amp)
