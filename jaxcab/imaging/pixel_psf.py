"""Pixelated PSF (HST/JWST-like): extended light by FFT convolution, point sources by a
bilinearly shifted kernel, both in lenstronomy's ``PSF(psf_type='PIXEL')`` conventions.

The kernel is an odd-sized image centred on its middle pixel, normalised to unit sum, sampled
on pixels of side ``pixel_scale / supersampling_factor`` (``supersampling_factor = 1``: the
data's pixels).

Extended light (as lenstronomy's ``ImageModel`` with ``compute_mode='regular'``). The surface
brightness ``S`` is evaluated on ``grid.extended(m).supersampled(s)``;

- default: ``S`` is averaged over each pixel's ``s x s`` sub-pixels, times the pixel area (flux
  per pixel), then convolved with the pixel-scale kernel (a supersampled kernel is first summed
  into pixels, lenstronomy's ``degrade_kernel``; odd factors only);
- ``supersampled_convolution=True`` (needs ``s`` = the kernel's supersampling factor): ``S`` is
  convolved on the sub-pixel grid with the supersampled kernel, then averaged into pixels
  (lenstronomy's ``supersampling_convolution=True`` with ``supersampling_kernel_size=None``).

The convolution is a zero-padded linear convolution by real FFTs (measured on this 2-core CPU
for kernels of 25-75 pixels on 74-124 pixel regions, batches of 1-16: 15-30x faster than
``lax.conv``, to ~1e-12 of the image sum), and the ``m``-pixel margin is then cut off. With
``m`` >= the kernel radius (the default) a region equals the same pixels of an infinite-frame
convolution; ``m = 0`` gives lenstronomy's frame convolution (zero padding at the frame edge).

Point sources. A unit point source at sub-pixel coordinates (u, v) of the kernel's grid is
``K_interp(I - v, J - u)`` on the sub-pixel grid, summed into pixels: ``K_interp`` is the
bilinear interpolation of the kernel (zero beyond it), which is lenstronomy's
``add_layer2image`` (``scipy.ndimage.shift(order=1)`` of the kernel placed at the nearest
sub-pixel). Bilinear weights are separable, so a source is ``W_y @ K @ W_x.T`` with two
small hat-function matrices: cheap, and piecewise linear (finite gradients) in the position.
One difference, on purpose: lenstronomy drops the fraction of the outermost kernel ring that the
shift moves outside the kernel's window (its shift uses ``mode='constant'``), so its point
source loses ``<= frac x (edge ring)`` of its flux and jumps when the nearest sub-pixel changes;
here the flux is conserved and the image is continuous in position. For kernels whose edge is
small (any real PSF stamp) the two agree to the edge value times the sub-pixel shift.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import is_concrete, is_int
from jaxcab.imaging.grid import PixelGrid


def _check_kernel(kernel) -> np.ndarray:
    k = np.asarray(kernel, dtype=float)
    if k.ndim != 2:
        raise ValueError(f"PixelPSF.kernel must be a 2-D array, got shape {k.shape}")
    if k.shape[0] % 2 == 0 or k.shape[1] % 2 == 0:
        raise ValueError(
            f"PixelPSF.kernel must have odd sizes (centred on its middle pixel), got {k.shape}"
        )
    if not np.all(np.isfinite(k)):
        raise ValueError("PixelPSF.kernel contains NaN or inf values")
    total = float(k.sum())
    if not total > 0.0:
        raise ValueError(f"PixelPSF.kernel must have a positive sum, got {total!r}")
    return k


class PixelPSF(eqx.Module):
    """A pixelated PSF.

    Fields: ``kernel`` (``(ky, kx)``, odd sizes, normalised to unit sum at construction; an
    array, so it can be differentiated or vmapped), ``supersampling_factor`` (static int >= 1:
    the kernel's pixels are ``pixel_scale / supersampling_factor`` arcsec), ``variance_map``
    (None, or lenstronomy's ``psf_variance_map`` on the data's pixels, the shape of
    :attr:`pixel_kernel`, >= 0: around a point source of amplitude ``A`` the pixel variance
    grows by ``variance_map * A²``, see :mod:`jaxcab.likelihood.imaging`). ``ValueError`` for
    even sizes, NaN/inf values, a non-positive sum, or a bad variance map. Negative kernel
    pixels (e.g. from a PSF subtraction) are allowed.
    """

    kernel: Float[Array, "ky kx"]
    supersampling_factor: int = eqx.field(static=True)
    variance_map: Float[Array, "py px"] | None = None

    def __init__(self, kernel: Float[ArrayLike, "ky kx"], supersampling_factor: int = 1,
                 variance_map: Float[ArrayLike, "py px"] | None = None):
        s = supersampling_factor
        if not is_int(s) or s < 1:
            raise ValueError(f"PixelPSF.supersampling_factor must be an int >= 1, got {s!r}")
        self.supersampling_factor = int(s)
        if is_concrete(kernel):
            k = _check_kernel(kernel)
            self.kernel = jnp.asarray(k / k.sum(), dtype=jnp.float64)
        else:  # rebuilt inside a transform: keep the tracer, normalise symbolically
            self.kernel = kernel / jnp.sum(kernel)
        if variance_map is None or not is_concrete(variance_map):
            self.variance_map = variance_map
            return
        vm = np.asarray(variance_map, dtype=float)
        want = tuple(self.pixel_kernel.shape)
        if vm.shape != want:
            raise ValueError(
                f"PixelPSF.variance_map must have the shape of the pixel-scale kernel {want}, "
                f"got {vm.shape}"
            )
        if not np.all(np.isfinite(vm)) or np.any(vm < 0):
            raise ValueError("PixelPSF.variance_map must be finite and >= 0")
        self.variance_map = jnp.asarray(vm, dtype=jnp.float64)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.kernel.shape)

    @property
    def pixel_kernel(self) -> Float[Array, "py px"]:
        """The kernel on the data's pixels (a supersampled one summed over pixels, centred as
        lenstronomy's ``degrade_kernel``; only odd supersampling factors)."""
        s = self.supersampling_factor
        if s == 1:
            return self.kernel
        if s % 2 == 0:
            raise ValueError(
                f"a kernel supersampled by an even factor ({s}) has its centre on a pixel "
                "corner: convolve with supersampled_convolution=True instead"
            )
        ky, kx = self.shape
        pads = []
        for n in (ky, kx):
            n_low = int(round(n / s))
            n_low += 1 - n_low % 2
            pads.append(((n_low * s - n) // 2, n_low))
        (py, ny), (px, nx) = pads
        k = jnp.pad(self.kernel, ((py, py), (px, px)))
        return k.reshape(ny, s, nx, s).sum(axis=(1, 3))

    def margin(self, supersampled_convolution: bool = False) -> int:
        """Kernel radius in whole data pixels: the margin that makes a region exact."""
        ky, kx = self.pixel_kernel.shape if not supersampled_convolution else self.shape
        r = max(ky, kx) // 2
        s = self.supersampling_factor if supersampled_convolution else 1
        return -(-r // s)


# ---------------------------------------------------------------------------- extended light
def _fft_convolve_same(images: Array, kernel: Array) -> Array:
    """Zero-padded linear convolution of ``(*b, ny, nx)`` images, cropped to the input shape."""
    ny, nx = images.shape[-2:]
    ky, kx = kernel.shape
    shape = (ny + ky - 1, nx + kx - 1)
    spec = jnp.fft.rfft2(images, shape) * jnp.fft.rfft2(kernel, shape)
    full = jnp.fft.irfft2(spec, shape)
    oy, ox = (ky - 1) // 2, (kx - 1) // 2
    return full[..., oy : oy + ny, ox : ox + nx]


class PixelBlur(eqx.Module):
    """Binning + pixel-PSF convolution of one region (built by :func:`pixel_blur_operator`).

    Calling it on surface brightness ``(*batch, Ny, Nx)`` on the margin-extended supersampled
    grid gives flux per pixel ``(*batch, ny, nx)``.
    """

    kernel: Float[Array, "ky kx"]
    pixel_area: float = eqx.field(static=True)
    supersampling: int = eqx.field(static=True)
    margin: int = eqx.field(static=True)
    supersampled_convolution: bool = eqx.field(static=True)

    def __call__(self, sb: Float[ArrayLike, "*batch Ny Nx"]) -> Float[Array, "*batch ny nx"]:
        sb = jnp.asarray(sb, dtype=jnp.float64)
        s, m = self.supersampling, self.margin
        lead, (big_y, big_x) = sb.shape[:-2], sb.shape[-2:]
        if big_y % s or big_x % s:
            raise ValueError(f"image shape {sb.shape[-2:]} is not a multiple of {s}")

        def bin_(a):
            return a.reshape(*lead, a.shape[-2] // s, s, a.shape[-1] // s, s).mean(axis=(-3, -1))

        if self.supersampled_convolution:
            out = bin_(_fft_convolve_same(sb, self.kernel))
        else:
            out = _fft_convolve_same(bin_(sb), self.kernel)
        ny, nx = out.shape[-2] - 2 * m, out.shape[-1] - 2 * m
        return self.pixel_area * out[..., m : m + ny, m : m + nx]


def pixel_blur_operator(
    psf: PixelPSF,
    grid: PixelGrid,
    supersampling: int = 1,
    margin: int | None = None,
    *,
    supersampled_convolution: bool = False,
) -> PixelBlur:
    """The :class:`PixelBlur` turning surface brightness on
    ``grid.extended(margin).supersampled(supersampling)`` into flux per pixel on ``grid``.

    ``margin=None``: :meth:`PixelPSF.margin` (exact regions). A smaller margin zero-pads the
    light beyond it (``margin=0`` is lenstronomy's convolution of its whole frame).
    ``supersampled_convolution=True`` needs ``supersampling == psf.supersampling_factor``.
    """
    s = int(supersampling)
    if supersampled_convolution and s > 1:
        if s != psf.supersampling_factor:
            raise ValueError(
                f"supersampled_convolution needs supersampling ({s}) equal to the kernel's "
                f"supersampling_factor ({psf.supersampling_factor})"
            )
        kernel = psf.kernel
    else:
        supersampled_convolution = False
        kernel = psf.pixel_kernel
    if margin is None:
        margin = psf.margin(supersampled_convolution)
    if not is_int(margin) or margin < 0:
        raise ValueError(f"margin must be an integer >= 0, got {margin!r}")
    return PixelBlur(kernel, grid.pixel_area, s, int(margin), supersampled_convolution)


def render_surface_brightness(
    surface_brightness,
    grid: PixelGrid,
    psf: PixelPSF,
    supersampling: int = 1,
    margin: int | None = None,
    *,
    supersampled_convolution: bool = False,
) -> Float[Array, "*batch ny nx"]:
    """Flux per pixel on ``grid`` of ``surface_brightness(x, y)`` (arcsec -> flux / arcsec²,
    possibly with a leading batch axis), through the pixel PSF (see :func:`pixel_blur_operator`)."""
    blur = pixel_blur_operator(
        psf, grid, supersampling, margin, supersampled_convolution=supersampled_convolution
    )
    x, y = grid.extended(blur.margin).supersampled(supersampling).coordinates()
    return blur(surface_brightness(x, y))


# ----------------------------------------------------------------------------- point sources
def _hat_weights(
    centres: Array, pixel_scale: float, position: Array, n_kernel: int, s: int
) -> Float[Array, "k n n_kernel"]:
    """Bilinear weights, summed over each pixel's ``s`` sub-pixels, of the kernel's samples
    for sources at ``position`` (shape ``(k,)``) on the 1-D grid of pixel ``centres``."""
    d = pixel_scale / s
    sub = (jnp.arange(s, dtype=jnp.float64) - 0.5 * (s - 1)) * d
    sub_centres = centres[:, None] + sub[None, :]  # (n, s)
    r = 0.5 * (n_kernel - 1)
    u = (sub_centres[None] - position[:, None, None]) / d + r  # kernel index coordinate
    a = jnp.arange(n_kernel, dtype=jnp.float64)
    w = jnp.maximum(0.0, 1.0 - jnp.abs(u[..., None] - a))  # (k, n, s, n_kernel)
    return w.sum(axis=2)


def point_source_basis_xy(
    psf: PixelPSF,
    x_centres: Float[ArrayLike, " nx"],
    y_centres: Float[ArrayLike, " ny"],
    pixel_scale: float,
    x: Float[ArrayLike, " n"],
    y: Float[ArrayLike, " n"],
) -> Float[Array, "n ny nx"]:
    """Unit-flux point sources at ``(x[k], y[k])`` (arcsec) on the grid of pixel centres
    ``x_centres`` (columns), ``y_centres`` (rows); shape ``(n, ny, nx)``. Each sums to 1 when
    the shifted kernel lies inside the grid."""
    s = psf.supersampling_factor
    ky, kx = psf.shape
    x = jnp.atleast_1d(jnp.asarray(x, dtype=jnp.float64))
    y = jnp.atleast_1d(jnp.asarray(y, dtype=jnp.float64))
    wx = _hat_weights(jnp.asarray(x_centres, dtype=jnp.float64), pixel_scale, x, kx, s)
    wy = _hat_weights(jnp.asarray(y_centres, dtype=jnp.float64), pixel_scale, y, ky, s)
    return jnp.einsum("kia,ab,kjb->kij", wy, psf.kernel, wx)


def variance_map_basis_xy(
    psf: PixelPSF,
    x_centres: Float[ArrayLike, " nx"],
    y_centres: Float[ArrayLike, " ny"],
    pixel_scale: float,
    x: Float[ArrayLike, " n"],
    y: Float[ArrayLike, " n"],
) -> Float[Array, "n ny nx"]:
    """``psf.variance_map`` centred on ``(x[k], y[k])`` (pixel-aligned arcsec, as
    :func:`point_source_basis_xy`) by the same bilinear shift on the data's pixels (not
    normalised, not supersampled: lenstronomy's ``add_layer2image`` of the map, see the
    module docstring for the outer ring); shape ``(n, ny, nx)``, per unit amplitude²."""
    if psf.variance_map is None:
        raise ValueError("this PixelPSF has no variance_map")
    vy, vx = psf.variance_map.shape
    x = jnp.atleast_1d(jnp.asarray(x, dtype=jnp.float64))
    y = jnp.atleast_1d(jnp.asarray(y, dtype=jnp.float64))
    wx = _hat_weights(jnp.asarray(x_centres, dtype=jnp.float64), pixel_scale, x, vx, 1)
    wy = _hat_weights(jnp.asarray(y_centres, dtype=jnp.float64), pixel_scale, y, vy, 1)
    return jnp.einsum("kia,ab,kjb->kij", wy, psf.variance_map, wx)


def point_source_basis(
    psf: PixelPSF, grid: PixelGrid, x: Float[ArrayLike, " n"], y: Float[ArrayLike, " n"]
) -> Float[Array, "n ny nx"]:
    """:func:`point_source_basis_xy` on ``grid`` (sky positions, any orientation: the stamp is
    placed in pixel space, as lenstronomy)."""
    u, v = grid.to_aligned(x, y)
    return point_source_basis_xy(psf, grid.u, grid.v, grid.pixel_scale, u, v)


def point_source_image(
    psf: PixelPSF,
    grid: PixelGrid,
    x: Float[ArrayLike, " n"],
    y: Float[ArrayLike, " n"],
    amp: Float[ArrayLike, " n"],
) -> Float[Array, "ny nx"]:
    """Sum of point sources of flux ``amp[k]`` at ``(x[k], y[k])`` on ``grid``; ``(ny, nx)``."""
    amp = jnp.atleast_1d(jnp.asarray(amp, dtype=jnp.float64))
    return jnp.tensordot(amp, point_source_basis(psf, grid, x, y), axes=1)


def has_psf_variance_map(psf) -> bool:
    """Whether ``psf`` is a PixelPSF with a variance map (the likelihood's PSF-model term)."""
    return isinstance(psf, PixelPSF) and psf.variance_map is not None


def amplitude_box(frame: PixelGrid, x, y) -> tuple[Array, Array]:
    """``(column, row)`` of the 5 x 5 data box of lenstronomy 1.14.2's ``estimate_amp`` for
    point sources at ``(x, y)`` (arcsec): ``round(col - 0.49999)``, ``round(row - 0.49999)``."""
    row, col = frame.arcsec_to_pixel(x, y)
    return jnp.round(col - 0.49999), jnp.round(row - 0.49999)


__all__ = [
    "PixelBlur",
    "PixelPSF",
    "amplitude_box",
    "has_psf_variance_map",
    "pixel_blur_operator",
    "point_source_basis",
    "point_source_basis_xy",
    "point_source_image",
    "render_surface_brightness",
    "variance_map_basis_xy",
]
