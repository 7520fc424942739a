"""Mock images: a lensed extended source, optional lens light, PSF-shaped point sources, noise.

:func:`simulate_image` renders, on a full frame (e.g. 200 x 200 pixels at 0.05"/pix):

- the *arc*: the source light evaluated at the ray-shot positions ``beta = ray_shoot(lens,
  x, y)`` of the sub-pixel centres of the frame grown by a PSF margin and supersampled
  (``frame.extended(m).supersampled(s)``), then binned and PSF-convolved by the two separable
  matrices of :func:`~jaxcab.imaging.psf.blur_operator` (flux per pixel), or for a
  :class:`~jaxcab.imaging.pixel_psf.PixelPSF` by the FFT convolution of
  :func:`~jaxcab.imaging.pixel_psf.pixel_blur_operator`;
- the *lens light* (optional): the deflector's light, unlensed, on the same grid and PSF;
- the *point sources*: the quasar images at their own image-plane positions and fluxes,
  rendered as the pixel-integrated PSF (:func:`~jaxcab.imaging.psf.point_source_image`) or
  the shifted pixel kernel (:func:`~jaxcab.imaging.pixel_psf.point_source_image`).
  They are never tied to the lens (paper §3.2.1): their positions and fluxes are inputs.

The model is arc + lens light + point sources; the noisy data add background + Poisson noise
(:func:`~jaxcab.imaging.noise.add_noise`, one or ``n`` realisations from one key); the noise
map is the rms of the *noiseless* model, ``sqrt(sigma_bkg² + max(model, 0) / t_exp)``
(lenstronomy's ``C_D_model``). With ``cutouts``, all of these are also returned as padded
cutout stacks (:func:`~jaxcab.imaging.cutouts.stack_cutouts`), the pixels of the same
full-frame images (same noise).

Because the light is traced with a margin of ``m >= `` the PSF kernel radius around the frame,
the pixels near the frame edge receive the light from outside; lenstronomy instead pads its
frame with the edge pixels (``mode='nearest'``) there, so the two differ within ``m`` pixels
of the frame edge only.

Memory: the arc is evaluated row block by row block (``jax.lax.map`` with ``batch_size=
chunk_rows`` sub-pixel rows), so the peak memory of the lens and source evaluation is that
of ``chunk_rows`` rows, whatever the frame size and supersampling.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, PRNGKeyArray

from jaxcab._checks import is_int
from jaxcab.imaging import pixel_psf
from jaxcab.imaging.cutouts import Cutout, stack_cutouts, validate_cutouts
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel, add_noise, noise_map
from jaxcab.imaging.psf import GaussianPSF, blur_operator, point_source_image, required_margin
from jaxcab.lensing import ray_shoot
from jaxcab.light.base import LightProfile
from jaxcab.light.point_source import PointSources
from jaxcab.mass.base import LensProfile


class CutoutImages(eqx.Module):
    """The images of a :class:`SimulatedImage` on its cutouts, stacked and zero-padded to
    ``(n_cut, H, W)`` (``data``: ``(n_cut, H, W)`` or ``(n, n_cut, H, W)``); ``mask`` is
    True on real cutout pixels. Fields as in :class:`SimulatedImage`."""

    model: Float[Array, "n_cut H W"]
    arc_model: Float[Array, "n_cut H W"]
    point_source_model: Float[Array, "n_cut H W"]
    noise_map: Float[Array, "n_cut H W"]
    data: Float[Array, "*n n_cut H W"]
    mask: Bool[Array, "n_cut H W"]
    cutouts: tuple[Cutout, ...] = eqx.field(static=True)
    lens_light_model: Float[Array, "n_cut H W"] | None = None


class SimulatedImage(eqx.Module):
    """Result of :func:`simulate_image` (count rate per pixel, e.g. photons/s/pixel).

    - ``model``: noiseless image, arc + point sources, ``(ny, nx)``;
    - ``arc_model``: the lensed extended source alone (for SNR_arc, paper App. A);
    - ``point_source_model``: the point sources alone;
    - ``lens_light_model``: the (unlensed) lens light alone (zeros without lens light);
    - ``noise_map``: rms of the noiseless model, ``sqrt(sigma_bkg² + max(model, 0)/t_exp)``;
    - ``data``: ``model`` + noise, ``(ny, nx)``, or ``(n, ny, nx)`` for ``n`` realisations;
    - ``cutouts``: the same on the cutouts (:class:`CutoutImages`), or None;
    - ``frame``, ``supersampling``, ``margin``: the rendering settings (static).
    """

    model: Float[Array, "ny nx"]
    arc_model: Float[Array, "ny nx"]
    point_source_model: Float[Array, "ny nx"]
    noise_map: Float[Array, "ny nx"]
    data: Float[Array, "*n ny nx"]
    cutouts: CutoutImages | None
    frame: PixelGrid = eqx.field(static=True)
    supersampling: int = eqx.field(static=True)
    margin: int = eqx.field(static=True)
    lens_light_model: Float[Array, "ny nx"] | None = None


def _check_positive_int(name: str, value) -> int:
    if not is_int(value) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


@eqx.filter_jit
def render_arc(
    lens: LensProfile | None,
    source_light: LightProfile,
    frame: PixelGrid,
    psf: GaussianPSF | pixel_psf.PixelPSF,
    supersampling: int,
    margin: int,
    chunk_rows: int = 64,
) -> Float[Array, "ny nx"]:
    """The lensed, supersampled, PSF-convolved source light on ``frame`` (flux per pixel).

    ``lens=None``: the unlensed source. The surface brightness is evaluated on
    ``frame.extended(margin).supersampled(supersampling)`` in blocks of ``chunk_rows``
    sub-pixel rows (memory-safe for large frames); ``margin`` must cover the PSF kernel.
    Compiled once per frame, settings and model structure.
    """
    grid = frame.extended(margin).supersampled(supersampling)
    xs, ys = grid.x, grid.y

    def row(y_row):
        x = xs
        y = jnp.broadcast_to(y_row, xs.shape)
        if lens is not None:
            x, y = ray_shoot(lens, x, y)
        return source_light.surface_brightness(x, y)

    sb = jax.lax.map(row, ys, batch_size=min(int(chunk_rows), grid.ny))
    if isinstance(psf, pixel_psf.PixelPSF):
        return pixel_psf.pixel_blur_operator(psf, frame, supersampling, margin)(sb)
    return blur_operator(psf, frame, supersampling, margin)(sb)


def simulate_image(
    lens: LensProfile | None,
    source_light: LightProfile | None,
    point_sources: PointSources | None,
    frame: PixelGrid,
    psf: GaussianPSF | pixel_psf.PixelPSF,
    noise: NoiseModel,
    *,
    key: PRNGKeyArray,
    lens_light: LightProfile | None = None,
    supersampling: int = 3,
    cutouts: Sequence[Cutout] | None = None,
    n_realizations: int | None = None,
    margin: int | None = None,
    chunk_rows: int = 64,
    gaussian_shot_noise: bool = False,
) -> SimulatedImage:
    """Mock image of a lensed source and its point-source images (see the module docstring).

    Arguments: the ``lens`` (any :class:`~jaxcab.mass.base.LensProfile`, or None for an
    unlensed source); the ``source_light`` with its amplitudes set (or None: point sources
    only); the ``point_sources`` in the image plane (or None); the ``frame`` grid; the
    ``psf`` (:class:`~jaxcab.imaging.psf.GaussianPSF` or
    :class:`~jaxcab.imaging.pixel_psf.PixelPSF`, convolved with its pixel-scale kernel);
    ``lens_light``: the deflector light (unlensed, amplitudes set) or None; the ``noise``
    model (background rms, exposure time); ``key``: the JAX PRNG key of the noise;
    ``supersampling`` of the extended light (default 3); ``cutouts``
    (validated against the frame: off-frame or overlapping cutouts raise ``ValueError``);
    ``n_realizations``: None for one noisy image ``(ny, nx)``, an int ``n`` for
    ``(n, ny, nx)`` (``add_noise(key, model, noise, n)``); ``margin`` (pixels, default the
    PSF kernel radius, :meth:`~jaxcab.imaging.pixel_psf.PixelPSF.margin` for a pixel PSF);
    ``chunk_rows`` (sub-pixel rows per evaluation block);
    ``gaussian_shot_noise`` (see :func:`~jaxcab.imaging.noise.add_noise`).
    """
    if not isinstance(frame, PixelGrid):
        raise ValueError(f"frame must be a PixelGrid, got {type(frame).__name__}")
    s = _check_positive_int("supersampling", supersampling)
    chunk_rows = _check_positive_int("chunk_rows", chunk_rows)
    is_pixel = isinstance(psf, pixel_psf.PixelPSF)
    if not is_pixel and not isinstance(psf, GaussianPSF):
        raise ValueError(f"psf must be a GaussianPSF or a PixelPSF, got {type(psf).__name__}")
    if lens_light is not None and not isinstance(lens_light, LightProfile):
        raise ValueError(f"lens_light must be a LightProfile or None, got {type(lens_light)}")
    if margin is None:
        margin = psf.margin() if is_pixel else required_margin(psf, frame.pixel_scale, s)
    if cutouts is not None:
        cutouts = tuple(cutouts)
        validate_cutouts(frame, cutouts)
    if source_light is not None:
        arc = render_arc(lens, source_light, frame, psf, s, int(margin), chunk_rows)
    else:
        arc = jnp.zeros(frame.shape)
    if lens_light is not None:
        light = render_arc(None, lens_light, frame, psf, s, int(margin), chunk_rows)
    else:
        light = jnp.zeros(frame.shape)
    if point_sources is not None:
        render_ps = pixel_psf.point_source_image if is_pixel else point_source_image
        ps = render_ps(psf, frame, point_sources.x, point_sources.y, point_sources.amp)
    else:
        ps = jnp.zeros(frame.shape)
    model = arc + light + ps
    data = add_noise(key, model, noise, n_realizations, gaussian_shot_noise=gaussian_shot_noise)
    rms = noise_map(model, noise)
    on_cutouts = None
    if cutouts is not None:
        stacked, mask = stack_cutouts(jnp.stack([model, arc, ps, rms, light]), cutouts)
        data_cut, _ = stack_cutouts(data, cutouts)
        on_cutouts = CutoutImages(*stacked[:4], data_cut, mask, cutouts, stacked[4])
    return SimulatedImage(model, arc, ps, rms, data, on_cutouts, frame, s, int(margin), light)
