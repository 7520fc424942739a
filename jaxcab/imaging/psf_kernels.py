"""Synthetic non-Gaussian PSF stamps for mocks (a stand-in for HST/JWST PSF models).

:func:`hst_like_kernel` is *not* a TinyTim/WebbPSF model: it is a smooth, deliberately
non-Gaussian stamp with the features that matter for a fit (a Moffat core of a given FWHM,
whose power-law wings carry ~3% of the flux beyond 2 FWHM (a Gaussian: 1.5e-5), an
Airy-like first ring, four diffraction spikes at 45 degrees, a slight ellipticity), sampled
at the centres of sub-pixels of ``pixel_scale / supersampling`` and normalised to unit sum,
ready for
:class:`~jaxcab.imaging.pixel_psf.PixelPSF`.
"""

from __future__ import annotations

import numpy as np

from jaxcab._checks import is_int
from jaxcab.imaging.pixel_psf import PixelPSF

MOFFAT_BETA = 3.0
RING_FRACTION = 0.02  # ring peak relative to the core peak
SPIKE_FRACTION = 0.03  # spike amplitude relative to the core peak, at r = FWHM
CORE_AXIS_RATIO = 0.95


def hst_like_kernel(
    fwhm: float, pixel_scale: float, supersampling: int = 3, radius: int = 10
) -> np.ndarray:
    """The stamp ``((2 radius + 1) s, (2 radius + 1) s)``, ``s = supersampling`` (odd), of
    the HST-like PSF described in the module docstring; ``fwhm`` (arcsec) of the Moffat core
    (beta = 3), ``radius`` in data pixels (the stamp's half-width: also the convolution
    margin). Raises ``ValueError`` for non-positive sizes or an even ``supersampling``."""
    if not (np.isfinite(fwhm) and fwhm > 0 and np.isfinite(pixel_scale) and pixel_scale > 0):
        raise ValueError(f"fwhm and pixel_scale must be > 0, got {fwhm!r}, {pixel_scale!r}")
    s, r_pix = supersampling, radius
    if not is_int(s) or s < 1 or s % 2 == 0:
        raise ValueError(f"supersampling must be an odd integer >= 1, got {s!r}")
    if not is_int(r_pix) or r_pix < 1:
        raise ValueError(f"radius must be an integer >= 1 (pixels), got {r_pix!r}")
    n = (2 * r_pix + 1) * s
    d = pixel_scale / s
    u = (np.arange(n) - (n - 1) / 2) * d
    x, y = np.meshgrid(u, u)
    r = np.hypot(x, y)
    alpha = fwhm / (2.0 * np.sqrt(2.0 ** (1.0 / MOFFAT_BETA) - 1.0))
    r_ell = np.hypot(x, y / CORE_AXIS_RATIO) * np.sqrt(CORE_AXIS_RATIO)
    core = (1.0 + (r_ell / alpha) ** 2) ** -MOFFAT_BETA
    ring = RING_FRACTION * np.exp(-0.5 * ((r - 1.3 * fwhm) / (0.15 * fwhm)) ** 2)
    spikes = np.zeros_like(r)
    width = 0.5 * d  # about one sub-pixel across: a line, not aliased
    for angle in (np.pi / 4, 3 * np.pi / 4):
        perp = -np.sin(angle) * x + np.cos(angle) * y
        spikes += np.exp(-0.5 * (perp / width) ** 2)
    spikes *= SPIKE_FRACTION / (1.0 + (r / fwhm) ** 2)
    k = core + ring + spikes
    return k / k.sum()


def hst_like_psf(
    fwhm: float, pixel_scale: float, supersampling: int = 3, radius: int = 10
) -> PixelPSF:
    """:func:`hst_like_kernel` as a :class:`~jaxcab.imaging.pixel_psf.PixelPSF`."""
    return PixelPSF(hst_like_kernel(fwhm, pixel_scale, supersampling, radius), supersampling)
