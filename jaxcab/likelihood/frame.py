"""Full-frame image likelihood with given amplitudes (what herculens / lenstronomy users write).

:func:`frame_model` renders the model image of a whole frame from models whose amplitudes are
set (no linear solve): the lensed extended source, the optional lens light (both on the frame
grown by a PSF margin and supersampled, in row blocks, binned and PSF-convolved as
:func:`~jaxcab.likelihood.simulate.simulate_image` does) and the point sources.
:func:`frame_log_likelihood` scores it against the data with lenstronomy's
``ImageData.log_likelihood``: ``-1/2 sum mask (data - model)² / C``, ``C`` the model-based
variance ``sigma_bkg² + max(model, 0) / t_exp`` or the square of a given noise map.

Both are pure and traceable in the models (jit, grad, vmap over parameter sets); frame,
PSF, supersampling and margin are configuration: concrete values, closed over (not passed as
traced arguments) under ``jit``. For cutouts with linear amplitudes solved
use :func:`~jaxcab.likelihood.imaging.log_likelihood`.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import is_int
from jaxcab.imaging import pixel_psf
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel, variance
from jaxcab.imaging.psf import GaussianPSF, point_source_image, required_margin
from jaxcab.light.base import LightProfile
from jaxcab.light.point_source import PointSources
from jaxcab.likelihood.simulate import render_arc
from jaxcab.mass.base import LensProfile


def _margin(psf, frame: PixelGrid, s: int, margin: int | None) -> int:
    needed = (
        psf.margin()
        if isinstance(psf, pixel_psf.PixelPSF)
        else required_margin(psf, frame.pixel_scale, s)
    )
    if margin is None:
        return int(needed)
    if not is_int(margin) or margin < needed:
        raise ValueError(
            f"margin must be an int >= the PSF kernel radius ({needed} pixels), got {margin!r}"
        )
    return int(margin)


def frame_model(
    lens: LensProfile | None,
    source_light: LightProfile | None,
    point_sources: PointSources | None,
    frame: PixelGrid,
    psf: GaussianPSF | pixel_psf.PixelPSF,
    *,
    lens_light: LightProfile | None = None,
    supersampling: int = 3,
    margin: int | None = None,
    chunk_rows: int = 64,
) -> Float[Array, "ny nx"]:
    """Model image of ``frame`` (flux per pixel, ``frame.shape``) with the models' own
    amplitudes: arc (``source_light`` through ``lens``; ``lens=None`` unlensed) + lens light
    + point sources (image-plane positions and fluxes); any of the three may be None.

    ``supersampling``: sub-pixels per pixel side for the extended light; ``margin``: pixels of
    light traced outside the frame (default and minimum the PSF kernel radius, a smaller
    one raises ``ValueError``); ``chunk_rows``: sub-pixel rows per evaluation block."""
    if not isinstance(frame, PixelGrid):
        raise TypeError(f"frame must be a PixelGrid, got {type(frame).__name__}")
    if not isinstance(psf, (GaussianPSF, pixel_psf.PixelPSF)):
        raise TypeError(f"psf must be a GaussianPSF or a PixelPSF, got {type(psf).__name__}")
    for name, value in (("supersampling", supersampling), ("chunk_rows", chunk_rows)):
        if not is_int(value) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    if lens is not None and not isinstance(lens, LensProfile):
        raise TypeError(f"lens must be a LensProfile or None, got {type(lens).__name__}")
    for name, light in (("source_light", source_light), ("lens_light", lens_light)):
        if light is not None and not isinstance(light, LightProfile):
            raise TypeError(f"{name} must be a LightProfile or None, got {type(light).__name__}")
    if point_sources is not None and not isinstance(point_sources, PointSources):
        raise TypeError(f"point_sources must be PointSources or None, got {type(point_sources)}")
    s = int(supersampling)
    m = _margin(psf, frame, s, margin)
    model = jnp.zeros(frame.shape)
    if source_light is not None:
        model = model + render_arc(lens, source_light, frame, psf, s, m, int(chunk_rows))
    if lens_light is not None:
        model = model + render_arc(None, lens_light, frame, psf, s, m, int(chunk_rows))
    if point_sources is not None:
        render = (
            pixel_psf.point_source_image
            if isinstance(psf, pixel_psf.PixelPSF)
            else point_source_image
        )
        model = model + render(psf, frame, point_sources.x, point_sources.y, point_sources.amp)
    return model


def frame_log_likelihood(
    data: Float[ArrayLike, "*n ny nx"],
    model: Float[ArrayLike, "ny nx"],
    noise: NoiseModel | Float[ArrayLike, "ny nx"],
    mask: Float[ArrayLike, "ny nx"] | None = None,
) -> Float[Array, "*n"]:
    """``-1/2 sum mask (data - model)² / C`` (lenstronomy's ``ImageData.log_likelihood``).

    ``noise``: a :class:`~jaxcab.imaging.noise.NoiseModel` (C = sigma_bkg² + max(model, 0) /
    t_exp, the model-based variance) or a noise map (rms per pixel, C = rms²); ``mask``: 1 on
    the pixels that count (default all). ``data`` may carry leading realisation axes."""
    model = jnp.asarray(model, jnp.float64)
    data = jnp.asarray(data, jnp.float64)
    if model.ndim != 2 or data.shape[-2:] != model.shape:
        raise ValueError(
            f"data {data.shape} must end with the model image's shape {model.shape} (ny, nx)"
        )
    if isinstance(noise, NoiseModel):
        c = variance(model, noise)
    else:
        rms = jnp.asarray(noise, jnp.float64)
        if rms.shape != model.shape:
            raise ValueError(f"noise map {rms.shape} must have the model's shape {model.shape}")
        c = rms * rms
    w = 1.0 if mask is None else jnp.asarray(mask, jnp.float64)
    if mask is not None and w.shape != model.shape:
        raise ValueError(f"mask {w.shape} must have the model's shape {model.shape}")
    return -0.5 * jnp.sum(w * (data - model) ** 2 / c, axis=(-2, -1))
