"""Quasar host galaxies for the mocks, from real HST data packaged in ``jaxcab/data/hst_galaxies``.

Two kinds of source (§3.1.2, Appendix C):

- an elliptical Sérsic drawn from single-Sérsic fits of COSMOS F814W galaxies
  (:func:`load_cosmos_sersics`, :func:`draw_cosmos_sersic`), for the high-SNR runs;
- a real galaxy, an HST/ACS F814W postage stamp interpolated in the source plane
  (:class:`InterpolatedImage`, :func:`load_aegis_stamps`, :func:`draw_real_galaxy`), for the main
  suite. The quasar sits at the host's centre: the light-weighted centroid of the stamp is put
  at (``center_x``, ``center_y``).

COSMOS fits -> jaxcab :class:`~jaxcab.light.sersic.Sersic`. The fits are GalSim's
``Sersic(n, half_light_radius).shear(g=|g|, beta=position_angle)``: a shear preserves area, so
the half-light radius is the circularised ("product-average") one, which is jaxcab's
``R_sersic``; the axis ratio of a reduced shear |g| is q = (1 - |g|) / (1 + |g|); ``beta``, the
major axis counter-clockwise from +x, is jaxcab's ``phi`` (wrapped into [-pi/2, pi/2)); ``n`` is
clipped to jaxcab's [0.5, 8] (all 276 fits lie in [0.50, 4.05]).

Sizes. Neither file gives redshifts, so the angular sizes are kept as measured by default
(``size_scale = 1``). Moving a galaxy of physical size fixed from z_cat to z_source = 1.9, as
paltas does for the paper's COSMOS hosts, multiplies its angular size by
D_A(z_cat) / D_A(1.9) (:func:`angular_size_scale`): 0.73 for z_cat = 0.5, 0.85 for 0.7, 0.95 for
1.0 (Planck18), a change within the catalogue's own size spread (half-light radii 0.18"-1.06",
5-95%). Pass ``size_scale`` (or ``size_scale=angular_size_scale(z_cat)``) to choose.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxcab import cosmology as _cosmology
from jaxcab._checks import as_float, check_range
from jaxcab.light.base import SingleAmplitudeLight, _broadcast
from jaxcab.light.sersic import Sersic
from jaxcab.mocks.lens_sampling import as_rng

Z_SOURCE = 1.9
COSMOS_SERSIC_FILE = "cosmos_sersics_sample_N300_cleaned.asc"
AEGIS_CATALOG_FILE = "AEGIS_F814w_catalog.fits"
N_SERSIC_RANGE = (0.5, 8.0)


def data_path(name: str = "") -> Path:
    """Path of a file in the packaged ``jaxcab/data/hst_galaxies`` folder."""
    return Path(str(importlib.resources.files("jaxcab").joinpath("data", "hst_galaxies", name)))


def angular_size_scale(z_catalog: float, z_source: float = Z_SOURCE, cosmology=None) -> float:
    """D_A(z_catalog) / D_A(z_source): the angular-size factor of a galaxy of fixed physical
    size moved from ``z_catalog`` to ``z_source`` (astropy Planck18 by default)."""
    return float(_cosmology.D_d(z_catalog, cosmology) / _cosmology.D_d(z_source, cosmology))


def _check_positive(name: str, value) -> float:
    v = float(value)
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


# ------------------------------------------------------------------------------------------
# COSMOS single-Sérsic fits


@dataclasses.dataclass(frozen=True, eq=False)
class CosmosSersicCatalog:
    """Single-Sérsic fits of COSMOS F814W galaxies, read-only arrays of shape (n,):
    ``ident`` (COSMOS id), ``n_sersic``, ``half_light_radius`` (arcsec, circularised),
    ``g_abs`` (|g|, reduced-shear ellipticity), ``position_angle`` (rad, major axis CCW from +x,
    in [0, 2 pi))."""

    ident: np.ndarray
    n_sersic: np.ndarray
    half_light_radius: np.ndarray
    g_abs: np.ndarray
    position_angle: np.ndarray

    def __len__(self) -> int:
        return int(self.ident.shape[0])


@functools.lru_cache(maxsize=4)
def load_cosmos_sersics(path: str | Path | None = None) -> CosmosSersicCatalog:
    """Read the COSMOS single-Sérsic fits (default: the packaged file)."""
    path = data_path(COSMOS_SERSIC_FILE) if path is None else Path(path)
    table = np.loadtxt(path, ndmin=2)
    if table.shape[1] < 5:
        raise ValueError(f"{path}: expected >= 5 columns, got {table.shape[1]}")
    cols = [np.array(table[:, k]) for k in range(5)]
    cols[0] = cols[0].astype(np.int64)
    for c in cols:
        c.setflags(write=False)
    return CosmosSersicCatalog(*cols)


@dataclasses.dataclass(frozen=True)
class SersicSourceParams:
    """An elliptical Sérsic host (jaxcab :class:`~jaxcab.light.sersic.Sersic` fields) and the
    catalogue row it came from (``ident``, ``index``)."""

    ident: int
    index: int
    amp: float
    R_sersic: float
    n_sersic: float
    q: float
    phi: float
    center_x: float = 0.0
    center_y: float = 0.0

    def light(self) -> Sersic:
        return Sersic(
            self.amp, self.R_sersic, self.n_sersic, self.q, self.phi, self.center_x, self.center_y
        )

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: (int(v) if k in ("ident", "index") else float(v)) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SersicSourceParams:
        try:
            return cls(**d)
        except TypeError as err:
            raise ValueError(f"not a SersicSourceParams dict: {err}") from err


def sersic_from_catalog(
    index: int,
    catalog: CosmosSersicCatalog | None = None,
    *,
    amp: float = 1.0,
    center_x: float = 0.0,
    center_y: float = 0.0,
    size_scale: float = 1.0,
) -> SersicSourceParams:
    """Row ``index`` of the COSMOS fits as Sérsic parameters (see the module docstring for the
    conversion). ``amp``: the Sérsic's surface brightness at R_sersic (flux / arcsec²);
    ``size_scale`` multiplies the half-light radius."""
    cat = load_cosmos_sersics() if catalog is None else catalog
    if not (isinstance(index, int | np.integer) and 0 <= index < len(cat)):
        raise ValueError(f"index must be an integer in [0, {len(cat)}), got {index!r}")
    size_scale = _check_positive("size_scale", size_scale)
    g = float(cat.g_abs[index])
    if not 0.0 <= g < 1.0:
        raise ValueError(f"catalogue row {index}: |g| = {g} is not in [0, 1)")
    phi = float(np.mod(cat.position_angle[index] + np.pi / 2, np.pi) - np.pi / 2)
    return SersicSourceParams(
        ident=int(cat.ident[index]),
        index=int(index),
        amp=float(amp),
        R_sersic=float(cat.half_light_radius[index]) * size_scale,
        n_sersic=float(np.clip(cat.n_sersic[index], *N_SERSIC_RANGE)),
        q=(1.0 - g) / (1.0 + g),
        phi=phi,
        center_x=float(center_x),
        center_y=float(center_y),
    )


def draw_cosmos_sersic(
    seed: np.random.Generator | int | None = None,
    catalog: CosmosSersicCatalog | None = None,
    *,
    amp: float = 1.0,
    center_x: float = 0.0,
    center_y: float = 0.0,
    size_scale: float = 1.0,
) -> SersicSourceParams:
    """A Sérsic host from a uniformly drawn row of the COSMOS fits (one variate)."""
    cat = load_cosmos_sersics() if catalog is None else catalog
    index = int(as_rng(seed).integers(len(cat)))
    return sersic_from_catalog(
        index, cat, amp=amp, center_x=center_x, center_y=center_y, size_scale=size_scale
    )


# ------------------------------------------------------------------------------------------
# real galaxy stamps


@dataclasses.dataclass(frozen=True, eq=False)
class GalaxyStamp:
    """One HST postage stamp: ``image[i, j]`` (row i along +y, column j along +x, counts
    per pixel as in the file, read-only float64), its ``pixel_scale`` (arcsec),
    ``noise_variance`` (per pixel, from the catalogue), AB ``mag`` and a reproducible
    ``name`` (``"AEGIS_<IDENT>"``)."""

    name: str
    ident: int
    image: np.ndarray
    pixel_scale: float
    noise_variance: float
    mag: float


@functools.lru_cache(maxsize=1)
def load_aegis_stamps() -> tuple[GalaxyStamp, ...]:
    """The five packaged AEGIS F814W stamps, in catalogue order."""
    from astropy.io import fits

    with fits.open(data_path(AEGIS_CATALOG_FILE)) as hdul:
        rows = hdul[1].data
        entries = [
            (
                int(r["IDENT"]),
                str(r["GAL_FILENAME"]).strip(),
                int(r["GAL_HDU"]),
                float(r["PIXEL_SCALE"]),
                float(r["NOISE_VARIANCE"]),
                float(r["MAG"]),
            )
            for r in rows
        ]
    stamps = []
    for ident, fname, hdu, scale, var, mag in entries:
        with fits.open(data_path(fname)) as hdul:
            image = np.array(hdul[hdu].data, dtype=np.float64)
        image.setflags(write=False)
        stamps.append(GalaxyStamp(f"AEGIS_{ident}", ident, image, scale, var, mag))
    return tuple(stamps)


def stamp_by_name(name: str) -> GalaxyStamp:
    stamps = load_aegis_stamps()
    for s in stamps:
        if s.name == name:
            return s
    raise ValueError(f"no stamp named {name!r}; available: {[s.name for s in stamps]}")


def _robust_sigma(values: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(values - np.median(values))))


def denoise_stamp(
    image: Float[ArrayLike, "ny nx"],
    *,
    smooth_sigma: float = 1.0,
    k_sigma: float = 2.0,
    border: int = 2,
) -> np.ndarray:
    """A light denoising of a noisy, background-subtracted stamp (numpy, float64).

    1. subtract the median of the ``border``-pixel frame (residual background);
    2. smooth with a Gaussian of ``smooth_sigma`` pixels (``scipy.ndimage.gaussian_filter``,
       flux-preserving, zero padding);
    3. the noise of the smoothed image, sigma_s, is the robust (MAD) rms of its frame;
    4. keep the connected region (8-connectivity) of pixels above ``k_sigma`` sigma_s that
       holds the brightest smoothed pixel, grown by one pixel; everything else, and any
       negative value, is set to 0.

    The result is the galaxy without its noise, its residual background (~5e-4 per pixel in
    these stamps, which over a whole stamp adds up to tens of per cent of the galaxy's flux)
    and neighbours detached from it; its outskirts below ~k sigma_s are set to 0 too.
    """
    from scipy import ndimage

    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2 or min(img.shape) <= 2 * border:
        raise ValueError(f"image must be 2-D and larger than the border, got {img.shape}")
    frame = np.ones(img.shape, dtype=bool)
    frame[border:-border, border:-border] = False
    img = img - np.median(img[frame])
    smooth = ndimage.gaussian_filter(img, smooth_sigma, mode="constant")
    sigma = _robust_sigma(smooth[frame])
    mask = smooth > k_sigma * sigma
    labels, _ = ndimage.label(mask, structure=np.ones((3, 3)))
    peak = labels[np.unravel_index(np.argmax(smooth), smooth.shape)]
    if peak == 0:
        raise ValueError("denoise_stamp: no pixel above the threshold")
    keep = ndimage.binary_dilation(labels == peak, structure=np.ones((3, 3)))
    return np.where(keep, np.maximum(smooth, 0.0), 0.0)


def _keys_cubic(t):
    """Keys (1981) cubic convolution kernel, a = -1/2 (weights sum to 1, integral 1)."""
    t = jnp.abs(t)
    near = (1.5 * t - 2.5) * t * t + 1.0
    far = ((-0.5 * t + 2.5) * t - 4.0) * t + 2.0
    return jnp.where(t <= 1.0, near, jnp.where(t < 2.0, far, 0.0))


def _linear(t):
    return jnp.maximum(1.0 - jnp.abs(t), 0.0)


def _interpolate(image, row, col, order: int):
    """Separable interpolation of ``image`` at fractional (row, col), zero outside."""
    kernel, lo, n_taps = (_keys_cubic, -1, 4) if order == 3 else (_linear, 0, 2)
    pad = 2
    padded = jnp.pad(image, pad)
    ny, nx = padded.shape

    def taps(coord, size):
        base = jnp.floor(coord)
        idx = base[..., None] + jnp.arange(lo, lo + n_taps)
        w = kernel(coord[..., None] - idx)
        # indices beyond the padding all land on a zero pixel of the padding
        return jnp.clip(idx + pad, 0, size - 1).astype(jnp.int32), w

    ri, wr = taps(row, ny)
    ci, wc = taps(col, nx)
    vals = padded[ri[..., :, None], ci[..., None, :]]
    return jnp.sum(vals * wr[..., :, None] * wc[..., None, :], axis=(-2, -1))


@eqx.filter_jit
def _unit_sb(profile, x, y):
    # jitted as a whole (once per structure and shape): eager calls would compile op by op
    return profile._unit_eager(x, y)


class InterpolatedImage(SingleAmplitudeLight):
    """A pixelated light distribution (a real galaxy stamp) interpolated in the source plane.

    The stamp pixel (row i, column j) sits, before rotation, at offset
    ((j - ref_col) ``pixel_scale``, (i - ref_row) ``pixel_scale``) from
    (``center_x``, ``center_y``); the stamp is then rotated by ``phi`` (rad, CCW) about that
    point. Surface brightness: ``amp * I(row, col) / pixel_scale²`` with ``image`` normalised to
    unit sum, so ``amp`` is the total flux (flux units) and it is conserved under any
    ``pixel_scale`` (a rescaling to the source redshift) or rotation; zero outside the stamp.

    Interpolation (``order``, static): 3 (default) is Keys' bicubic convolution (C1, exact for
    quadratics, may ring slightly negative next to sharp features), 1 is bilinear. Both are
    sums of separable kernels of unit integral over the samples, zero beyond the stamp's edge
    (the outermost samples fall off over 1 or 2 pixels), which makes the flux exactly
    ``amp``; they are differentiable in the position, centre, scale and angle.

    Build it with :meth:`from_stamp`, which normalises the image and puts the light-weighted
    centroid at the centre.
    """

    image: Float[Array, "ny nx"] = eqx.field(converter=as_float)
    amp: float = eqx.field(converter=as_float)
    pixel_scale: float = eqx.field(converter=as_float)
    center_x: float = eqx.field(converter=as_float)
    center_y: float = eqx.field(converter=as_float)
    phi: float = eqx.field(converter=as_float)
    ref_row: float = eqx.field(converter=as_float)
    ref_col: float = eqx.field(converter=as_float)
    order: int = eqx.field(static=True, default=3, kw_only=True)

    def __check_init__(self):
        owner = "InterpolatedImage"
        if self.order not in (1, 3):
            raise ValueError(f"{owner}.order must be 1 or 3, got {self.order!r}")
        if np.ndim(self.image) != 2 or min(np.shape(self.image)) < 1:
            raise ValueError(f"{owner}.image must be 2-D, got shape {np.shape(self.image)}")
        check_range("image", self.image, owner=owner)
        check_range("amp", self.amp, owner=owner)
        check_range("pixel_scale", self.pixel_scale, 0.0, lo_open=True, owner=owner)
        for name in ("center_x", "center_y", "phi", "ref_row", "ref_col"):
            check_range(name, getattr(self, name), owner=owner)

    @classmethod
    def from_stamp(
        cls,
        image: Float[ArrayLike, "ny nx"],
        pixel_scale: float,
        *,
        amp: float = 1.0,
        center_x: float = 0.0,
        center_y: float = 0.0,
        phi: float = 0.0,
        order: int = 3,
    ) -> InterpolatedImage:
        """Normalise ``image`` to unit sum and centre it on its light-weighted centroid
        (sum I (i, j) / sum I, over the image as given). Raises if its sum is not > 0."""
        img = np.asarray(image, dtype=np.float64)
        if img.ndim != 2:
            raise ValueError(f"image must be 2-D, got shape {img.shape}")
        total = img.sum()
        if not (np.isfinite(total) and total > 0):
            raise ValueError(f"image must have a finite, positive sum, got {total!r}")
        img = img / total
        rows, cols = np.indices(img.shape)
        return cls(
            img,
            amp,
            pixel_scale,
            center_x,
            center_y,
            phi,
            float(np.sum(img * rows)),
            float(np.sum(img * cols)),
            order=order,
        )

    def _unit(self, x, y):
        return _unit_sb(self, *_broadcast(x, y))

    def _unit_eager(self, x, y):
        dx, dy = x - self.center_x, y - self.center_y
        c, s = jnp.cos(self.phi), jnp.sin(self.phi)
        col = self.ref_col + (c * dx + s * dy) / self.pixel_scale
        row = self.ref_row + (-s * dx + c * dy) / self.pixel_scale
        out = _interpolate(self.image, row, col, self.order)
        return out / self.pixel_scale**2

    def total_flux(self) -> Float[Array, ""]:
        """``amp``, the flux integrated over the plane (the image sums to 1)."""
        return self.amp * jnp.sum(self.image)


@dataclasses.dataclass(frozen=True)
class RealGalaxyParams:
    """A real-galaxy host: the stamp's ``name``, total flux ``amp``, centre (arcsec, where
    the stamp's centroid goes), rotation ``phi`` (rad), source-plane ``pixel_scale``
    (arcsec), whether it is ``denoised`` (:func:`denoise_stamp` defaults) and the
    interpolation ``order``."""

    name: str
    amp: float
    center_x: float
    center_y: float
    phi: float
    pixel_scale: float
    denoised: bool = True
    order: int = 3

    def light(self) -> InterpolatedImage:
        stamp = stamp_by_name(self.name)
        image = denoise_stamp(stamp.image) if self.denoised else stamp.image
        return InterpolatedImage.from_stamp(
            image,
            self.pixel_scale,
            amp=self.amp,
            center_x=self.center_x,
            center_y=self.center_y,
            phi=self.phi,
            order=self.order,
        )

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.update(
            amp=float(self.amp),
            center_x=float(self.center_x),
            center_y=float(self.center_y),
            phi=float(self.phi),
            pixel_scale=float(self.pixel_scale),
            denoised=bool(self.denoised),
            order=int(self.order),
        )
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RealGalaxyParams:
        try:
            return cls(**d)
        except TypeError as err:
            raise ValueError(f"not a RealGalaxyParams dict: {err}") from err


def draw_real_galaxy(
    seed: np.random.Generator | int | None = None,
    *,
    amp: float = 1.0,
    center_x: float = 0.0,
    center_y: float = 0.0,
    size_scale: float = 1.0,
    random_rotation: bool = True,
    denoised: bool = True,
    order: int = 3,
) -> RealGalaxyParams:
    """A real-galaxy host: a stamp drawn uniformly (one variate), then a rotation angle
    uniform in [-pi, pi) (a second variate, drawn even if ``random_rotation`` is False, which
    sets phi = 0). The source-plane pixel scale is the stamp's (0.03") times ``size_scale``."""
    rng = as_rng(seed)
    stamps = load_aegis_stamps()
    stamp = stamps[int(rng.integers(len(stamps)))]
    phi = float(rng.uniform(-np.pi, np.pi))
    return RealGalaxyParams(
        name=stamp.name,
        amp=float(amp),
        center_x=float(center_x),
        center_y=float(center_y),
        phi=phi if random_rotation else 0.0,
        pixel_scale=stamp.pixel_scale * _check_positive("size_scale", size_scale),
        denoised=bool(denoised),
        order=int(order),
    )
