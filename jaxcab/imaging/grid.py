"""Regular pixel grids on the sky: pixel centres, pixel <-> arcsec, sub-grids, supersampling.

Convention (used by every module of ``jaxcab.imaging``):

- ``x`` points to the right and ``y`` up, in arcsec. An image is an array ``image[i, j]``:
  row ``i`` runs along ``y`` (row 0 at the bottom, smallest ``y``), column ``j`` along ``x``.
  This is lenstronomy's layout for ``transform_pix2angle = [[d, 0], [0, d]]``
  (``ra_coord[y-axis, x-axis]``).
- The centre of pixel ``(i, j)`` is ``x_j = x0 + (j - (nx - 1) / 2) d``,
  ``y_i = y0 + (i - (ny - 1) / 2) d``, with ``(x0, y0) = origin`` the centre of the frame
  (the lens centre by default, ``origin = (0, 0)``). For even ``nx`` the frame centre lies
  on a pixel corner.
- A pixel is the square ``[x_j - d/2, x_j + d/2] x [y_i - d/2, y_i + d/2]``.

Grids are configuration: all fields are static Python numbers, so a grid fixes the shapes
of what is computed on it and can be closed over or passed to ``eqx.filter_jit`` freely.
Derived grids (a window, a margin-extended grid, a supersampled grid) keep pixel centres
aligned with the parent: ``grid.extended(k).supersampled(s)`` is the set of sub-pixel
centres on which a cutout plus a PSF margin of ``k`` pixels is evaluated.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import is_int

#: HST-like pixel scale of the paper's mocks (arcsec).
DEFAULT_PIXEL_SCALE = 0.05


def _check_positive_int(name: str, value, owner: str) -> None:
    if not is_int(value) or value < 1:
        raise ValueError(f"{owner}.{name} must be a positive integer, got {value!r}")


class PixelGrid(eqx.Module):
    """A regular ``ny x nx`` grid of square pixels of side ``pixel_scale`` (arcsec).

    Fields (all static): ``nx``, ``ny`` (pixels, >= 1), ``pixel_scale`` (arcsec, > 0),
    ``origin = (x0, y0)`` (arcsec): the sky position of the centre of the frame.
    See the module docstring for the coordinate convention.
    """

    nx: int = eqx.field(static=True)
    ny: int = eqx.field(static=True)
    pixel_scale: float = eqx.field(static=True, default=DEFAULT_PIXEL_SCALE)
    origin: tuple[float, float] = eqx.field(static=True, default=(0.0, 0.0))

    def __init__(
        self,
        nx: int,
        ny: int,
        pixel_scale: float = DEFAULT_PIXEL_SCALE,
        origin: tuple[float, float] = (0.0, 0.0),
    ):
        _check_positive_int("nx", nx, "PixelGrid")
        _check_positive_int("ny", ny, "PixelGrid")
        self.nx = int(nx)
        self.ny = int(ny)
        pixel_scale = float(pixel_scale)
        if not (np.isfinite(pixel_scale) and pixel_scale > 0):
            raise ValueError(f"PixelGrid.pixel_scale must be > 0 (arcsec), got {pixel_scale!r}")
        self.pixel_scale = pixel_scale
        if len(origin) != 2 or not np.all(np.isfinite(np.asarray(origin, dtype=float))):
            raise ValueError(f"PixelGrid.origin must be two finite numbers, got {origin!r}")
        self.origin = (float(origin[0]), float(origin[1]))

    # ----------------------------------------------------------------------------- geometry
    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``: the shape of an image on this grid."""
        return (self.ny, self.nx)

    @property
    def pixel_area(self) -> float:
        """Pixel area (arcsec²)."""
        return self.pixel_scale**2

    @property
    def x(self) -> Float[Array, " nx"]:
        """Pixel-centre x coordinates of the columns (arcsec), shape ``(nx,)``."""
        j = jnp.arange(self.nx, dtype=jnp.float64)
        return self.origin[0] + (j - 0.5 * (self.nx - 1)) * self.pixel_scale

    @property
    def y(self) -> Float[Array, " ny"]:
        """Pixel-centre y coordinates of the rows (arcsec), shape ``(ny,)``."""
        i = jnp.arange(self.ny, dtype=jnp.float64)
        return self.origin[1] + (i - 0.5 * (self.ny - 1)) * self.pixel_scale

    def coordinates(self) -> tuple[Float[Array, "ny nx"], Float[Array, "ny nx"]]:
        """Pixel-centre coordinates ``(x, y)``, each of shape ``(ny, nx)`` (arcsec)."""
        x, y = jnp.meshgrid(self.x, self.y, indexing="xy")
        return x, y

    def pixel_to_arcsec(
        self, i: Float[ArrayLike, "*s"], j: Float[ArrayLike, "*s"]
    ) -> tuple[Float[Array, "*s"], Float[Array, "*s"]]:
        """Sky position ``(x, y)`` (arcsec) of the (fractional) pixel position (row ``i``,
        column ``j``); integer values give pixel centres."""
        i = jnp.asarray(i, dtype=jnp.float64)
        j = jnp.asarray(j, dtype=jnp.float64)
        x = self.origin[0] + (j - 0.5 * (self.nx - 1)) * self.pixel_scale
        y = self.origin[1] + (i - 0.5 * (self.ny - 1)) * self.pixel_scale
        return x, y

    def arcsec_to_pixel(
        self, x: Float[ArrayLike, "*s"], y: Float[ArrayLike, "*s"]
    ) -> tuple[Float[Array, "*s"], Float[Array, "*s"]]:
        """Fractional pixel position (row ``i``, column ``j``) of the sky position ``(x, y)``;
        the inverse of :meth:`pixel_to_arcsec`. ``round`` gives the pixel containing it."""
        x = jnp.asarray(x, dtype=jnp.float64)
        y = jnp.asarray(y, dtype=jnp.float64)
        j = (x - self.origin[0]) / self.pixel_scale + 0.5 * (self.nx - 1)
        i = (y - self.origin[1]) / self.pixel_scale + 0.5 * (self.ny - 1)
        return i, j

    def contains(self, x: ArrayLike, y: ArrayLike) -> np.ndarray:
        """Whether sky positions fall on the frame (pixel edges included); numpy bool array."""
        i, j = self.arcsec_to_pixel(np.asarray(x, float), np.asarray(y, float))
        i, j = np.asarray(i), np.asarray(j)
        return (i >= -0.5) & (i <= self.ny - 0.5) & (j >= -0.5) & (j <= self.nx - 0.5)

    # ------------------------------------------------------------------------ derived grids
    def window(self, row0: int, col0: int, ny: int, nx: int) -> PixelGrid:
        """The ``ny x nx`` block of pixels starting at (row ``row0``, column ``col0``) as its
        own grid, with pixel centres identical to the parent's. The block may extend past the
        frame (coordinates are extrapolated); cutouts validate that separately."""
        _check_positive_int("ny", ny, "PixelGrid.window")
        _check_positive_int("nx", nx, "PixelGrid.window")
        # centre of the block in parent pixel units
        ic = row0 + 0.5 * (ny - 1)
        jc = col0 + 0.5 * (nx - 1)
        x0 = self.origin[0] + (jc - 0.5 * (self.nx - 1)) * self.pixel_scale
        y0 = self.origin[1] + (ic - 0.5 * (self.ny - 1)) * self.pixel_scale
        return PixelGrid(nx, ny, self.pixel_scale, (x0, y0))

    def extended(self, margin: int) -> PixelGrid:
        """The grid grown by ``margin`` pixels on each side (same centre and pixel centres):
        ``(ny + 2 margin, nx + 2 margin)`` pixels. Used to trace rays around a cutout so the
        PSF convolution is exact at the cutout edges."""
        if not is_int(margin) or margin < 0:
            raise ValueError(f"margin must be an integer >= 0, got {margin!r}")
        m = int(margin)
        return PixelGrid(self.nx + 2 * m, self.ny + 2 * m, self.pixel_scale, self.origin)

    def supersampled(self, factor: int) -> PixelGrid:
        """The grid of sub-pixel centres for a supersampling ``factor`` ``s``: every pixel is
        split into ``s x s`` sub-pixels of side ``pixel_scale / s``; shape
        ``(ny s, nx s)``; sub-pixel ``(i s + a, j s + b)`` lies in pixel ``(i, j)``.
        These are lenstronomy's ``make_subgrid`` points."""
        _check_positive_int("supersampling factor", factor, "PixelGrid.supersampled")
        s = int(factor)
        return PixelGrid(self.nx * s, self.ny * s, self.pixel_scale / s, self.origin)

    def bin(self, image: Float[Array, "*b nys nxs"], factor: int) -> Float[Array, "*b ny nx"]:
        """Average ``factor x factor`` blocks of a supersampled image on this grid's
        ``supersampled(factor)`` grid back to its pixels (mean surface brightness)."""
        s = int(factor)
        image = jnp.asarray(image)
        if image.shape[-2:] != (self.ny * s, self.nx * s):
            raise ValueError(
                f"image of shape {image.shape} is not on the {s}x supersampled grid "
                f"{(self.ny * s, self.nx * s)}"
            )
        lead = image.shape[:-2]
        return image.reshape(*lead, self.ny, s, self.nx, s).mean(axis=(-3, -1))
