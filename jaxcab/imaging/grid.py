"""Regular pixel grids on the sky: pixel centres, pixel <-> arcsec, sub-grids, supersampling.

Convention (used by every module of ``jaxcab.imaging``):

- ``x`` points to the right and ``y`` up, in arcsec (for real data: ``x`` = RA offset, which
  grows to the *left* on the sky, ``y`` = Dec offset). An image is an array ``image[i, j]``:
  row ``i``, column ``j`` (lenstronomy's ``image[y-axis, x-axis]``).
- Pixel -> sky is affine (lenstronomy's ``transform_pix2angle`` ``T``):
  ``(x, y) = T @ (j, i) + const`` with ``T = d * M``, ``d = sqrt(|det T|)`` the
  ``pixel_scale`` and ``M = orientation`` (``|det M| = 1``; identity by default, ``diag(-1, 1)``
  for an HST image with RA growing to the left, a rotation for a rotated grid).
- Pixel-aligned coordinates ``(u, v) = M^-1 (x, y)`` (arcsec; equal to ``(x, y)`` for the
  identity): the centre of pixel ``(i, j)`` is ``u_j = u0 + (j - (nx - 1) / 2) d``,
  ``v_i = v0 + (i - (ny - 1) / 2) d``, with ``(u0, v0) = M^-1 origin`` and ``origin`` the
  sky position of the centre of the frame (the lens centre by default, ``(0, 0)``). For even
  ``nx`` the frame centre lies on a pixel corner. PSF convolution and point-source stamps
  act on the pixel axes, i.e. in ``(u, v)`` (as lenstronomy, which works in pixel space).
- A pixel is the square ``[u_j - d/2, u_j + d/2] x [v_i - d/2, v_i + d/2]`` in ``(u, v)``.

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


IDENTITY = ((1.0, 0.0), (0.0, 1.0))


def _check_positive_int(name: str, value, owner: str) -> None:
    if not is_int(value) or value < 1:
        raise ValueError(f"{owner}.{name} must be a positive integer, got {value!r}")


def _check_orientation(m) -> tuple[tuple[float, float], tuple[float, float]]:
    a = np.asarray(m, dtype=float)
    if a.shape != (2, 2) or not np.all(np.isfinite(a)):
        raise ValueError(f"PixelGrid.orientation must be a finite 2x2 matrix, got {m!r}")
    if not abs(abs(np.linalg.det(a)) - 1.0) < 1e-9:
        raise ValueError(
            f"PixelGrid.orientation must have |det| = 1 (the scale is pixel_scale), got det "
            f"{np.linalg.det(a)!r}; build grids from a pix->sky matrix with "
            "PixelGrid.from_transform"
        )
    return ((float(a[0, 0]), float(a[0, 1])), (float(a[1, 0]), float(a[1, 1])))


class PixelGrid(eqx.Module):
    """A regular ``ny x nx`` grid of square pixels of side ``pixel_scale`` (arcsec).

    Fields (all static): ``nx``, ``ny`` (pixels, >= 1), ``pixel_scale`` (arcsec, > 0),
    ``origin = (x0, y0)`` (arcsec): the sky position of the centre of the frame,
    ``orientation``: the 2x2 matrix ``M`` (``|det M| = 1``, default identity) of the
    pix -> sky map ``T = pixel_scale * M``. See the module docstring for the convention;
    :meth:`from_transform` builds a grid from lenstronomy's ``transform_pix2angle``.
    """

    nx: int = eqx.field(static=True)
    ny: int = eqx.field(static=True)
    pixel_scale: float = eqx.field(static=True, default=DEFAULT_PIXEL_SCALE)
    origin: tuple[float, float] = eqx.field(static=True, default=(0.0, 0.0))
    orientation: tuple[tuple[float, float], tuple[float, float]] = eqx.field(
        static=True, default=IDENTITY)

    def __init__(
        self,
        nx: int,
        ny: int,
        pixel_scale: float = DEFAULT_PIXEL_SCALE,
        origin: tuple[float, float] = (0.0, 0.0),
        orientation=IDENTITY,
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
        self.orientation = _check_orientation(orientation)

    @classmethod
    def from_transform(cls, nx: int, ny: int, transform_pix2angle, ra_at_xy_0: float,
                       dec_at_xy_0: float) -> PixelGrid:
        """The grid of lenstronomy's ``(transform_pix2angle, ra_at_xy_0, dec_at_xy_0)``:
        ``(x, y) = T @ (col, row) + (ra_at_xy_0, dec_at_xy_0)`` (arcsec) for pixel
        ``image[row, col]``; any non-singular ``T`` (flipped, rotated, sheared)."""
        t = np.asarray(transform_pix2angle, dtype=float)
        if t.shape != (2, 2) or not np.all(np.isfinite(t)):
            raise ValueError(f"transform_pix2angle must be a finite 2x2 matrix, got {t!r}")
        det = float(np.linalg.det(t))
        if not abs(det) > 0:
            raise ValueError(f"transform_pix2angle is singular (det {det!r})")
        d = float(np.sqrt(abs(det)))
        c = np.array([0.5 * (int(nx) - 1), 0.5 * (int(ny) - 1)])
        origin = t @ c + np.array([float(ra_at_xy_0), float(dec_at_xy_0)])
        return cls(nx, ny, d, (float(origin[0]), float(origin[1])), t / d)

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
    def aligned(self) -> bool:
        """Whether pixel-aligned and sky coordinates coincide (``orientation`` = identity)."""
        return self.orientation == IDENTITY

    @property
    def transform_pix2angle(self) -> np.ndarray:
        """lenstronomy's ``transform_pix2angle`` ``T = pixel_scale * orientation`` (2, 2)."""
        return self.pixel_scale * np.asarray(self.orientation)

    def _inverse(self) -> np.ndarray:
        return np.linalg.inv(np.asarray(self.orientation))

    @property
    def _uv0(self) -> tuple[float, float]:
        if self.aligned:
            return self.origin
        u0, v0 = self._inverse() @ np.asarray(self.origin)
        return float(u0), float(v0)

    def to_aligned(self, x: Float[ArrayLike, "*s"], y: Float[ArrayLike, "*s"]
                   ) -> tuple[Float[Array, "*s"], Float[Array, "*s"]]:
        """Pixel-aligned coordinates ``(u, v) = M^-1 (x, y)`` of sky positions (arcsec);
        the identity (same arrays) for an aligned grid. Linear: differentiable."""
        if self.aligned:
            return x, y
        (a, b), (c, e) = self._inverse()
        x = jnp.asarray(x, dtype=jnp.float64)
        y = jnp.asarray(y, dtype=jnp.float64)
        return a * x + b * y, c * x + e * y

    def to_sky(self, u: Float[ArrayLike, "*s"], v: Float[ArrayLike, "*s"]
               ) -> tuple[Float[Array, "*s"], Float[Array, "*s"]]:
        """Sky coordinates ``(x, y) = M (u, v)`` (arcsec) of pixel-aligned ones."""
        if self.aligned:
            return u, v
        (a, b), (c, e) = self.orientation
        u = jnp.asarray(u, dtype=jnp.float64)
        v = jnp.asarray(v, dtype=jnp.float64)
        return a * u + b * v, c * u + e * v

    @property
    def u(self) -> Float[Array, " nx"]:
        """Pixel-aligned coordinates ``u`` of the columns' centres (arcsec), ``(nx,)``."""
        j = jnp.arange(self.nx, dtype=jnp.float64)
        return self._uv0[0] + (j - 0.5 * (self.nx - 1)) * self.pixel_scale

    @property
    def v(self) -> Float[Array, " ny"]:
        """Pixel-aligned coordinates ``v`` of the rows' centres (arcsec), ``(ny,)``."""
        i = jnp.arange(self.ny, dtype=jnp.float64)
        return self._uv0[1] + (i - 0.5 * (self.ny - 1)) * self.pixel_scale

    def _require_aligned(self, what: str) -> None:
        if not self.aligned:
            raise ValueError(
                f"PixelGrid.{what} needs an aligned grid (orientation = identity), this one "
                f"has {self.orientation}: use coordinates() (sky) or u, v (pixel-aligned)"
            )

    @property
    def x(self) -> Float[Array, " nx"]:
        """Pixel-centre x coordinates of the columns (arcsec), shape ``(nx,)``; aligned grids
        only (``ValueError`` otherwise)."""
        self._require_aligned("x")
        return self.u

    @property
    def y(self) -> Float[Array, " ny"]:
        """Pixel-centre y coordinates of the rows (arcsec), shape ``(ny,)``; aligned grids
        only (``ValueError`` otherwise)."""
        self._require_aligned("y")
        return self.v

    def coordinates(self) -> tuple[Float[Array, "ny nx"], Float[Array, "ny nx"]]:
        """Sky coordinates ``(x, y)`` of the pixel centres, each of shape ``(ny, nx)`` (arcsec)."""
        u, v = jnp.meshgrid(self.u, self.v, indexing="xy")
        return self.to_sky(u, v)

    def pixel_to_arcsec(
        self, i: Float[ArrayLike, "*s"], j: Float[ArrayLike, "*s"]
    ) -> tuple[Float[Array, "*s"], Float[Array, "*s"]]:
        """Sky position ``(x, y)`` (arcsec) of the (fractional) pixel position (row ``i``,
        column ``j``); integer values give pixel centres."""
        i = jnp.asarray(i, dtype=jnp.float64)
        j = jnp.asarray(j, dtype=jnp.float64)
        u0, v0 = self._uv0
        u = u0 + (j - 0.5 * (self.nx - 1)) * self.pixel_scale
        v = v0 + (i - 0.5 * (self.ny - 1)) * self.pixel_scale
        return self.to_sky(u, v)

    def arcsec_to_pixel(
        self, x: Float[ArrayLike, "*s"], y: Float[ArrayLike, "*s"]
    ) -> tuple[Float[Array, "*s"], Float[Array, "*s"]]:
        """Fractional pixel position (row ``i``, column ``j``) of the sky position ``(x, y)``;
        the inverse of :meth:`pixel_to_arcsec`. ``round`` gives the pixel containing it."""
        x = jnp.asarray(x, dtype=jnp.float64)
        y = jnp.asarray(y, dtype=jnp.float64)
        u, v = self.to_aligned(x, y)
        u0, v0 = self._uv0
        j = (u - u0) / self.pixel_scale + 0.5 * (self.nx - 1)
        i = (v - v0) / self.pixel_scale + 0.5 * (self.ny - 1)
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
        u0, v0 = self._uv0
        uc = u0 + (jc - 0.5 * (self.nx - 1)) * self.pixel_scale
        vc = v0 + (ic - 0.5 * (self.ny - 1)) * self.pixel_scale
        if not self.aligned:
            (a, b), (c, e) = self.orientation
            uc, vc = a * uc + b * vc, c * uc + e * vc
        return PixelGrid(nx, ny, self.pixel_scale, (uc, vc), self.orientation)

    def extended(self, margin: int) -> PixelGrid:
        """The grid grown by ``margin`` pixels on each side (same centre and pixel centres):
        ``(ny + 2 margin, nx + 2 margin)`` pixels. Used to trace rays around a cutout so the
        PSF convolution is exact at the cutout edges."""
        if not is_int(margin) or margin < 0:
            raise ValueError(f"margin must be an integer >= 0, got {margin!r}")
        m = int(margin)
        return PixelGrid(self.nx + 2 * m, self.ny + 2 * m, self.pixel_scale, self.origin,
                         self.orientation)

    def supersampled(self, factor: int) -> PixelGrid:
        """The grid of sub-pixel centres for a supersampling ``factor`` ``s``: every pixel is
        split into ``s x s`` sub-pixels of side ``pixel_scale / s``; shape
        ``(ny s, nx s)``; sub-pixel ``(i s + a, j s + b)`` lies in pixel ``(i, j)``.
        These are lenstronomy's ``make_subgrid`` points."""
        _check_positive_int("supersampling factor", factor, "PixelGrid.supersampled")
        s = int(factor)
        return PixelGrid(self.nx * s, self.ny * s, self.pixel_scale / s, self.origin,
                         self.orientation)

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
