"""Gaussian PSF: extended light by two small matrices, point sources by erf differences.

Extended light. For a region of ``ny x nx`` output pixels (a cutout), the surface brightness
``S`` is evaluated at the sub-pixel centres of the region grown by a ``margin`` of ``m``
pixels on each side and supersampled ``s`` times (``grid.extended(m).supersampled(s)``,
shape ``((ny + 2m) s, (nx + 2m) s)``). Supersample binning and the Gaussian PSF are both
linear and separable, so the model image (flux per pixel) is

    model = K_y @ S @ K_x.T,        K_x: (nx, (nx + 2m) s),  K_y: (ny, (ny + 2m) s).

By default (as lenstronomy's ``PSF('GAUSSIAN')`` with ``supersampling_convolution=False``)
``K = d * G @ B``: ``B`` averages the ``s`` sub-pixels of each pixel (mean surface
brightness), then ``G`` convolves on the pixel grid with the *sampled* 1-D Gaussian
``exp(-k² / 2 sigma_pix²)``, ``|k| <= r``, normalised to unit sum, with
``r = int(truncation * sigma_pix + 0.5)`` (``scipy.ndimage.gaussian_filter``'s radius;
``sigma_pix = sigma / d``); the factor ``d`` in each matrix makes ``model`` surface brightness
times pixel area ``d²``, i.e. flux per pixel, lenstronomy's image units. The Gaussian is
sampled, not pixel-integrated: the box average of ``B`` already integrates the light over the
pixel. With ``supersampled_convolution=True`` the convolution is done on the sub-pixel grid
before binning (lenstronomy's ``supersampling_convolution=True``): ``K = d * B_out @ G_sub``.

Inside the frame a margin ``m >= r`` makes a cutout exactly equal to the same pixels of a
full-frame convolution (:func:`required_margin`). lenstronomy's full-frame convolution pads
with the edge pixels (``mode='nearest'``) within ``r`` pixels of the frame edge instead of
tracing the light there: pixels that close to the frame edge differ between the two.

Point sources. A point source of flux ``A`` at ``(x_s, y_s)`` is rendered as the Gaussian
integrated exactly over each pixel,
``A [Phi((x_j + d/2 - x_s)/sigma) - Phi((x_j - d/2 - x_s)/sigma)] x (same in y)``, smooth in
``x_s``, ``y_s``, ``sigma`` and ``A``; it sums to ``A`` over an infinite grid and is not
truncated. lenstronomy samples the truncated Gaussian on a sub-grid of
``point_source_supersampling_factor`` and shifts it by linear interpolation, which converges to
this integral as the factor grows (measured differences in ``tests/test_imaging.py``).
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtr
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import as_float, check_range, is_concrete
from jaxcab.imaging.grid import PixelGrid

#: HST-like PSF width of the paper's mocks (arcsec; FWHM ~ 0.188").
DEFAULT_SIGMA_PSF = 0.08
_FWHM_PER_SIGMA = 2.0 * np.sqrt(2.0 * np.log(2.0))


class GaussianPSF(eqx.Module):
    """Circular Gaussian PSF.

    Fields: ``sigma`` (arcsec, > 0; a parameter, differentiable), ``truncation`` (static,
    > 0, may be ``inf``): the extended-light kernel is cut at ``truncation`` sigma, as
    lenstronomy's ``PSF(truncation=5)``. Point sources are never truncated.
    """

    sigma: Float[Array, ""] = eqx.field(converter=as_float, default=DEFAULT_SIGMA_PSF)
    truncation: float = eqx.field(static=True, default=5.0)

    def __check_init__(self):
        check_range("sigma", self.sigma, 0.0, lo_open=True, owner="GaussianPSF")
        if not float(self.truncation) > 0:
            raise ValueError(f"GaussianPSF.truncation must be > 0, got {self.truncation!r}")

    @classmethod
    def from_fwhm(cls, fwhm: float, truncation: float = 5.0) -> GaussianPSF:
        """The PSF of a given FWHM (arcsec), ``sigma = fwhm / (2 sqrt(2 ln 2))``."""
        return cls(jnp.asarray(fwhm) / _FWHM_PER_SIGMA, truncation)

    @property
    def fwhm(self) -> Float[Array, ""]:
        """Full width at half maximum (arcsec)."""
        return self.sigma * _FWHM_PER_SIGMA


# ---------------------------------------------------------------------------- extended light
def kernel_radius(psf: GaussianPSF, pixel_scale: float, supersampling: int = 1) -> int:
    """Half-width ``r`` (in pixels of side ``pixel_scale / supersampling``) of the truncated
    sampled kernel, ``int(truncation * sigma_pix + 0.5)`` as ``scipy.ndimage``. Needs a
    concrete ``sigma``."""
    if not is_concrete(psf.sigma):
        raise ValueError("kernel_radius needs a concrete PSF sigma (not a tracer)")
    if np.isinf(psf.truncation):
        raise ValueError("an untruncated PSF (truncation=inf) has no finite kernel radius")
    sigma_pix = float(psf.sigma) / pixel_scale * supersampling
    return int(psf.truncation * sigma_pix + 0.5)


def required_margin(
    psf: GaussianPSF,
    pixel_scale: float,
    supersampling: int = 1,
    *,
    supersampled_convolution: bool = False,
) -> int:
    """Smallest margin (pixels) with which a region's model equals the same pixels of a
    full-frame convolution: the kernel radius, in whole pixels."""
    if supersampled_convolution and supersampling > 1:
        r_sub = kernel_radius(psf, pixel_scale, supersampling)
        return -(-r_sub // supersampling)
    return kernel_radius(psf, pixel_scale, 1)


def _gaussian_band(
    n_out: int, n_in: int, offset: int, sigma_pix: Array, truncation: float
) -> Float[Array, "n_out n_in"]:
    """``G[o, q] = w(q - o - offset)``: the normalised sampled Gaussian of width
    ``sigma_pix`` (grid units) cut at ``|k| <= int(truncation sigma_pix + 0.5)``."""
    radius = jnp.floor(truncation * sigma_pix + 0.5)  # piecewise constant: zero gradient
    k_all = jnp.arange(-n_in - n_out, n_in + n_out + 1, dtype=jnp.float64)
    w_all = jnp.where(jnp.abs(k_all) <= radius, jnp.exp(-0.5 * (k_all / sigma_pix) ** 2), 0.0)
    k = (jnp.arange(n_in)[None, :] - jnp.arange(n_out)[:, None] - offset).astype(jnp.float64)
    w = jnp.where(jnp.abs(k) <= radius, jnp.exp(-0.5 * (k / sigma_pix) ** 2), 0.0)
    return w / jnp.sum(w_all)


def blur_matrix(
    psf: GaussianPSF,
    n_out: int,
    pixel_scale: float,
    supersampling: int = 1,
    margin: int = 0,
    *,
    supersampled_convolution: bool = False,
) -> Float[Array, "n_out n_in"]:
    """The 1-D operator ``K`` (``(n_out, (n_out + 2 margin) supersampling)``) that bins and
    convolves one axis; includes the factor ``pixel_scale`` (see the module docstring)."""
    s = int(supersampling)
    n_in_pix = n_out + 2 * margin
    sigma_pix = psf.sigma / pixel_scale
    if supersampled_convolution and s > 1:
        g_sub = _gaussian_band(n_out * s, n_in_pix * s, margin * s, sigma_pix * s, psf.truncation)
        k = g_sub.reshape(n_out, s, n_in_pix * s).mean(axis=1)
    else:
        g = _gaussian_band(n_out, n_in_pix, margin, sigma_pix, psf.truncation)
        k = jnp.repeat(g, s, axis=1) / s
    return pixel_scale * k


class SeparableBlur(eqx.Module):
    """Binning + PSF of one region as two matrices: ``model = k_y @ S @ k_x.T``.

    ``k_y``: ``(ny, Ny)``, ``k_x``: ``(nx, Nx)`` with ``(Ny, Nx)`` the shape of the
    margin-extended supersampled grid. Calling it on ``S`` of shape ``(*batch, Ny, Nx)``
    (surface brightness, e.g. a stack of basis images) gives ``(*batch, ny, nx)`` flux per
    pixel. A pytree of arrays: it can be built inside ``jit`` and vmapped.
    """

    k_y: Float[Array, "ny Ny"]
    k_x: Float[Array, "nx Nx"]

    def __call__(self, sb: Float[ArrayLike, "*batch Ny Nx"]) -> Float[Array, "*batch ny nx"]:
        return jnp.matmul(jnp.matmul(self.k_y, sb), self.k_x.T)


def blur_operator(
    psf: GaussianPSF,
    grid: PixelGrid,
    supersampling: int = 1,
    margin: int | None = None,
    *,
    supersampled_convolution: bool = False,
) -> SeparableBlur:
    """The :class:`SeparableBlur` turning surface brightness on
    ``grid.extended(margin).supersampled(supersampling)`` into flux per pixel on ``grid``.

    ``margin=None`` uses :func:`required_margin` (needs a concrete sigma). A concrete margin
    smaller than that raises ``ValueError`` (light from outside would be silently lost).
    ``supersampled_convolution``: convolve before binning (see the module docstring).
    With a traced sigma (inside ``jit``/``grad``) the check is skipped: choose the margin for
    the largest sigma the fit may reach.
    """
    if margin is None:
        margin = required_margin(
            psf, grid.pixel_scale, supersampling, supersampled_convolution=supersampled_convolution
        )
    elif is_concrete(psf.sigma) and not np.isinf(psf.truncation):
        need = required_margin(
            psf, grid.pixel_scale, supersampling, supersampled_convolution=supersampled_convolution
        )
        if margin < need:
            raise ValueError(
                f"margin={margin} pixels is smaller than the PSF kernel radius ({need} pixels "
                f"for sigma={float(psf.sigma)}, truncation={psf.truncation})"
            )
    opts = dict(supersampled_convolution=supersampled_convolution)
    return SeparableBlur(
        blur_matrix(psf, grid.ny, grid.pixel_scale, supersampling, margin, **opts),
        blur_matrix(psf, grid.nx, grid.pixel_scale, supersampling, margin, **opts),
    )


def render_surface_brightness(
    surface_brightness,
    grid: PixelGrid,
    psf: GaussianPSF,
    supersampling: int = 1,
    margin: int | None = None,
    *,
    supersampled_convolution: bool = False,
) -> Float[Array, "*batch ny nx"]:
    """Flux per pixel on ``grid`` of a surface-brightness function ``surface_brightness(x, y)``
    (arcsec -> flux / arcsec²; it may return a leading batch axis, e.g. a basis ``(n, *shape)``),
    evaluated on the margin-extended supersampled grid and blurred by :func:`blur_operator`."""
    if margin is None:
        margin = required_margin(
            psf, grid.pixel_scale, supersampling, supersampled_convolution=supersampled_convolution
        )
    x, y = grid.extended(margin).supersampled(supersampling).coordinates()
    blur = blur_operator(
        psf, grid, supersampling, margin, supersampled_convolution=supersampled_convolution
    )
    return blur(surface_brightness(x, y))


# ----------------------------------------------------------------------------- point sources
def _phi_difference(a: Array, b: Array) -> Array:
    """``Phi(b) - Phi(a)`` for ``a <= b``, evaluated in the tail where it is accurate."""
    upper = a > 0.0
    return jnp.where(upper, ndtr(-a) - ndtr(-b), ndtr(b) - ndtr(a))


def pixel_fractions(
    centres: Float[ArrayLike, " n"],
    pixel_scale: float,
    position: Float[ArrayLike, " k"],
    sigma: Float[ArrayLike, ""],
) -> Float[Array, "k n"]:
    """Fraction of a 1-D Gaussian (mean ``position``, width ``sigma``) falling in each pixel
    ``[c - d/2, c + d/2]`` of the 1-D grid of pixel ``centres``; shape ``(k, n)``."""
    centres = jnp.asarray(centres, dtype=jnp.float64)[None, :]
    position = jnp.atleast_1d(jnp.asarray(position, dtype=jnp.float64))[:, None]
    half = 0.5 * pixel_scale
    a = (centres - half - position) / sigma
    b = (centres + half - position) / sigma
    return _phi_difference(a, b)


def point_source_basis_xy(
    psf: GaussianPSF,
    x_centres: Float[ArrayLike, " nx"],
    y_centres: Float[ArrayLike, " ny"],
    pixel_scale: float,
    x: Float[ArrayLike, " n"],
    y: Float[ArrayLike, " n"],
) -> Float[Array, "n ny nx"]:
    """:func:`point_source_basis` on the grid of pixel centres ``x_centres`` (columns) and
    ``y_centres`` (rows): arrays, so it vmaps over stacked cutouts
    (:func:`~jaxcab.imaging.cutouts.cutout_pixel_centres`)."""
    fx = pixel_fractions(x_centres, pixel_scale, x, psf.sigma)
    fy = pixel_fractions(y_centres, pixel_scale, y, psf.sigma)
    return fy[:, :, None] * fx[:, None, :]


def point_source_basis(
    psf: GaussianPSF,
    grid: PixelGrid,
    x: Float[ArrayLike, " n"],
    y: Float[ArrayLike, " n"],
) -> Float[Array, "n ny nx"]:
    """Unit-flux point sources at ``(x[k], y[k])`` (arcsec) on ``grid``: the pixel-integrated
    PSF, shape ``(n, ny, nx)``; ``basis[k].sum()`` -> 1 for a source well inside the grid.
    Any orientation: the Gaussian is integrated over the pixels in pixel space."""
    u, v = grid.to_aligned(x, y)
    return point_source_basis_xy(psf, grid.u, grid.v, grid.pixel_scale, u, v)


def point_source_image(
    psf: GaussianPSF,
    grid: PixelGrid,
    x: Float[ArrayLike, " n"],
    y: Float[ArrayLike, " n"],
    amp: Float[ArrayLike, " n"],
) -> Float[Array, "ny nx"]:
    """Sum of point sources of flux ``amp[k]`` (image units: flux summed over pixels) at
    ``(x[k], y[k])``, rendered on ``grid`` through ``psf``; shape ``(ny, nx)``."""
    amp = jnp.atleast_1d(jnp.asarray(amp, dtype=jnp.float64))
    u, v = grid.to_aligned(x, y)
    fx = pixel_fractions(grid.u, grid.pixel_scale, u, psf.sigma)
    fy = pixel_fractions(grid.v, grid.pixel_scale, v, psf.sigma)
    return jnp.einsum("k,ki,kj->ij", amp, fy, fx)
