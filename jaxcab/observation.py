"""An observed quad: a user's own image with its instrument, ready to fit.

:class:`Observation` holds what a fit needs and nothing it cannot know: the data image
``data`` (ny, nx) in counts/s, the frame :class:`~jaxcab.imaging.grid.PixelGrid` (arcsec,
origin = the chosen centre, usually the lens), the PSF (:class:`~jaxcab.imaging.psf.GaussianPSF`
or :class:`~jaxcab.imaging.pixel_psf.PixelPSF`), the noise (a
:class:`~jaxcab.imaging.noise.NoiseModel`: background rms + exposure time, and optionally a
per-pixel rms map ``noise_map`` that then replaces the model-based variance in the likelihood,
as lenstronomy's ``noise_map``), the four quasar image positions ``x_images``, ``y_images``
(arcsec; image k belongs to cutout k and is index k of the flux ratios), the cutouts, the
supersampling of the extended light, and optionally the redshifts. It is fitted exactly as a
:class:`~jaxcab.mocks.Mock` (``fit_macromodel(obs)``, ``fit_cab(obs, init=macro_fit)``), except
that no truth exists: ``init="truth"`` needs an observation made by :meth:`Observation.from_mock`.

Build one by hand with :func:`make_observation` (finds the images and cutouts if not given),
from a mock with :meth:`Observation.from_mock`, from FITS files with
:func:`jaxcab.io.fits.read_observation`, from lenstronomy's ``kwargs_data`` / ``kwargs_psf``
with :func:`jaxcab.io.lenstronomy.observation_from_kwargs` (any pix -> sky transform: the
frame may be flipped or rotated, see :mod:`jaxcab.imaging.grid`), or from the shared real-quad
folders with :func:`jaxcab.io.real_quads.load_real_quad`. With a PSF variance map
(:class:`~jaxcab.imaging.pixel_psf.PixelPSF`) the 5 x 5 pixel box that sets each image's
variance amplitude must lie in its cutout (checked).

Automatic image positions (:func:`find_quasar_images`), the rule:

1. candidates are the pixels at least as large as every other pixel within
   ``min_separation`` (arcsec, Chebyshev distance in pixels, default 0.15") and strictly
   larger than those of them that come first in row-major order (of equal pixels, e.g. a
   peak between two pixels, the first is the candidate; a flat plateau has none), inside
   ``mask`` where given;
2. the ``n`` (default 4) with the highest pixel values are kept (ties: lower row, then
   lower column first); fewer than ``n`` raises ``ValueError``;
3. each is refined to sub-pixel precision by a 1-D parabola through the logarithm of the
   peak pixel and its two neighbours along each axis (exact for a Gaussian peak; the shift
   is clipped to half a pixel; non-positive values leave the pixel centre);
4. labels: image 0 is the brightest peak (highest pixel value), images 1, 2, 3 follow
   counter-clockwise (increasing position angle about the centroid of the ``n`` positions).

The labelling depends only on the image, so the same file always gives the same labels.
Cutouts not given are made by :func:`jaxcab.imaging.cutouts.make_cutouts` (the paper's rule).
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
from jaxtyping import ArrayLike, Float

from jaxcab._checks import is_int
from jaxcab.imaging.cutouts import Cutout, make_cutouts, validate_cutouts
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel
from jaxcab.imaging.pixel_psf import PixelPSF, amplitude_box, has_psf_variance_map
from jaxcab.imaging.psf import GaussianPSF

#: Default minimal separation of two automatically found quasar images (arcsec).
DEFAULT_MIN_SEPARATION = 0.15


@dataclasses.dataclass(frozen=True, eq=False)
class Observation:
    """An observed quad (see the module docstring); validated at construction.

    - ``data`` (ny, nx): the image, counts/s per pixel, finite;
    - ``frame``: its :class:`PixelGrid` (the shape of ``data``);
    - ``psf``: :class:`GaussianPSF` or :class:`PixelPSF`;
    - ``noise``: :class:`NoiseModel` (``sigma_bkg`` counts/s, ``t_exp`` s);
    - ``x_images``, ``y_images`` (4,): quasar image positions (arcsec), on the frame;
    - ``cutouts``: one :class:`Cutout` per image (image k inside cutout k), disjoint;
    - ``supersampling``: of the extended light (int >= 1);
    - ``noise_map`` (ny, nx) or None: per-pixel rms (counts/s), > 0 and finite on the
      cutouts (infinite elsewhere is allowed: a masked pixel, e.g. weight 0);
    - ``z_lens``, ``z_source``: optional redshifts (0 < z_lens < z_source);
    - ``name``: free text; ``metadata``: free dict (e.g. the FITS file names).
    """

    data: np.ndarray
    frame: PixelGrid
    psf: GaussianPSF | PixelPSF
    noise: NoiseModel
    x_images: np.ndarray
    y_images: np.ndarray
    cutouts: tuple[Cutout, ...]
    supersampling: int = 1
    noise_map: np.ndarray | None = None
    z_lens: float | None = None
    z_source: float | None = None
    name: str = ""
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)
    _truth: Any = None  # the Mock's Truth (from_mock only): init="truth" for tests

    def __post_init__(self):
        if not isinstance(self.frame, PixelGrid):
            raise ValueError(f"frame must be a PixelGrid, got {type(self.frame).__name__}")
        data = np.asarray(self.data, dtype=np.float64)
        if data.shape != self.frame.shape:
            raise ValueError(f"data shape {data.shape} differs from the frame's {self.frame.shape}")
        if not np.all(np.isfinite(data)):
            raise ValueError(f"data has {int(np.sum(~np.isfinite(data)))} NaN/inf pixels")
        object.__setattr__(self, "data", data)
        if not isinstance(self.psf, GaussianPSF | PixelPSF):
            raise ValueError(
                f"psf must be a GaussianPSF or a PixelPSF, got {type(self.psf).__name__}"
            )
        if not isinstance(self.noise, NoiseModel):
            raise ValueError(f"noise must be a NoiseModel, got {type(self.noise).__name__}")
        s = self.supersampling
        if not is_int(s) or s < 1:
            raise ValueError(f"supersampling must be a positive integer, got {s!r}")
        object.__setattr__(self, "supersampling", int(s))
        x = np.atleast_1d(np.asarray(self.x_images, dtype=np.float64))
        y = np.atleast_1d(np.asarray(self.y_images, dtype=np.float64))
        if x.shape != (4,) or y.shape != (4,):
            raise ValueError(
                f"x_images and y_images must hold the 4 images of a quad, got shapes "
                f"{x.shape} and {y.shape}"
            )
        object.__setattr__(self, "x_images", x)
        object.__setattr__(self, "y_images", y)
        cutouts = tuple(self.cutouts)
        object.__setattr__(self, "cutouts", cutouts)
        validate_cutouts(self.frame, cutouts, x, y)  # on frame, disjoint, image k in cutout k
        _check_variance_boxes(self.frame, self.psf, cutouts, x, y)
        if self.noise_map is not None:
            rms = np.asarray(self.noise_map, dtype=np.float64)
            if rms.shape != data.shape:
                raise ValueError(
                    f"noise_map shape {rms.shape} differs from the data's {data.shape}"
                )
            if np.any(np.isnan(rms)) or np.any(rms <= 0):
                raise ValueError("noise_map (rms) must be > 0 and not NaN")
            for k, c in enumerate(cutouts):
                if not np.all(np.isfinite(c.extract(rms))):
                    raise ValueError(
                        f"noise_map is infinite (weight 0, a masked pixel) inside cutout {k}: "
                        "masked pixels in a cutout are not supported; move or shrink the cutout"
                    )
            object.__setattr__(self, "noise_map", rms)
        for name in ("z_lens", "z_source"):
            z = getattr(self, name)
            if z is not None:
                if not (np.isfinite(z) and z > 0):
                    raise ValueError(f"{name} must be > 0, got {z!r}")
                object.__setattr__(self, name, float(z))
        if self.z_lens is not None and self.z_source is not None and self.z_lens >= self.z_source:
            raise ValueError(f"z_lens ({self.z_lens}) must be below z_source ({self.z_source})")

    # -- what a fit asks of a Mock --------------------------------------------------------
    @property
    def has_truth(self) -> bool:
        return self._truth is not None

    @property
    def truth(self):
        """The mock's :class:`~jaxcab.mocks.mock.Truth` (only for :meth:`from_mock`)."""
        if self._truth is None:
            raise ValueError(
                "this Observation has no truth (real or hand-built data): init='truth' needs "
                "a Mock or Observation.from_mock(mock); use init='generic' or a fit result"
            )
        return self._truth

    @property
    def smooth_lens(self):
        """The true smooth lens (only for :meth:`from_mock`)."""
        return self.truth.lens_params.lens()

    @property
    def noise_rms(self) -> np.ndarray:
        """(ny, nx) rms of each pixel: ``noise_map``, or that of the NoiseModel at the data
        (``sqrt(sigma_bkg² + max(data, 0) / t_exp)``)."""
        if self.noise_map is not None:
            return self.noise_map
        sb, t = float(self.noise.sigma_bkg), float(self.noise.t_exp)
        return np.sqrt(sb**2 + np.maximum(self.data, 0.0) / t)

    @classmethod
    def from_mock(cls, mock, *, data: np.ndarray | None = None, keep_truth: bool = True,
                  noise_map: bool = False) -> Observation:
        """The observation of a :class:`~jaxcab.mocks.Mock` (its data, instrument, cutouts,
        true image positions, redshifts). ``data``: another image of the same frame (e.g.
        a noise realisation). ``keep_truth``: keep the truth (``init="truth"``) or drop it,
        as for real data. ``noise_map=True``: use the mock's rms map (of its noiseless model)
        instead of the model-based variance."""
        st = mock.settings
        return cls(
            data=mock.data if data is None else data, frame=mock.frame, psf=mock.psf,
            noise=mock.noise, x_images=mock.truth.x_images, y_images=mock.truth.y_images,
            cutouts=mock.cutouts, supersampling=mock.supersampling,
            noise_map=mock.noise_map if noise_map else None,
            z_lens=st.get("z_lens"), z_source=st.get("z_source"),
            name=f"{mock.case} seed {mock.seed}", _truth=mock.truth if keep_truth else None,
        )


def _check_variance_boxes(frame, psf, cutouts, x, y) -> None:
    """With a PSF variance map the likelihood estimates each image's amplitude from the
    5 x 5 data pixels at (round(col - 0.49999), round(row - 0.49999)), lenstronomy's box
    (:mod:`jaxcab.likelihood.imaging`): that box must lie in the image's cutout."""
    if not has_psf_variance_map(psf):
        return
    cols, rows = (np.asarray(v) for v in amplitude_box(frame, x, y))
    for k, c in enumerate(cutouts):
        r, q = int(rows[k]), int(cols[k])
        if not (c.contains_pixel(r - 2, q - 2) and c.contains_pixel(r + 2, q + 2)):
            raise ValueError(
                f"quasar image {k}: the 5x5 pixel box (rows {r - 2}..{r + 2}, columns "
                f"{q - 2}..{q + 2}) that sets its PSF-variance amplitude is not inside cutout "
                f"{k} {c}: use larger cutouts"
            )


def _local_maxima(image: np.ndarray, r: int, mask: np.ndarray | None) -> np.ndarray:
    """Boolean map of the pixels >= every other pixel within Chebyshev radius r and > those
    before them in row-major order (ties: the first pixel wins)."""
    ny, nx = image.shape
    pad = np.pad(image, r, constant_values=-np.inf)
    is_max = np.ones(image.shape, dtype=bool)
    above_some = np.zeros(image.shape, dtype=bool)  # not on a flat plateau
    for di in range(-r, r + 1):
        for dj in range(-r, r + 1):
            if di == 0 and dj == 0:
                continue
            other = pad[r + di:r + di + ny, r + dj:r + dj + nx]
            is_max &= (image > other) if (di, dj) < (0, 0) else (image >= other)
            above_some |= (image > other) & np.isfinite(other)
    is_max &= above_some
    if mask is not None:
        is_max &= mask
    return is_max


def _parabola_shift(lo: float, mid: float, hi: float) -> float:
    if not (lo > 0 and mid > 0 and hi > 0):
        return 0.0
    a, b, c = np.log(lo), np.log(mid), np.log(hi)
    den = a - 2.0 * b + c
    if not den < 0:
        return 0.0
    return float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))


def find_quasar_images(
    image: Float[ArrayLike, "ny nx"],
    frame: PixelGrid,
    n: int = 4,
    *,
    min_separation: float = DEFAULT_MIN_SEPARATION,
    mask: np.ndarray | None = None,
    exclude_radius: float = 0.3,
) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``(x, y)`` (arcsec, each (n,)) of the ``n`` brightest point-like peaks of
    ``image``, labelled by the module docstring's rule (brightest first, then
    counter-clockwise about their centroid). ``mask`` (ny, nx) bool: where to look.
    ``exclude_radius`` (arcsec): peaks closer than this to (0, 0), the lens centre by the
    convention of the arcsec grid, are ignored: the deflector's light peaks there (a Sérsic core of
    n ~ 4 is as sharp as the PSF), no quad image does; 0 turns it off."""
    image = np.asarray(image, dtype=np.float64)
    if image.shape != frame.shape:
        raise ValueError(f"image shape {image.shape} differs from the frame's {frame.shape}")
    if not np.all(np.isfinite(image)):
        raise ValueError("image has NaN/inf pixels")
    if not is_int(n) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if not (np.isfinite(min_separation) and min_separation > 0):
        raise ValueError(f"min_separation must be > 0 arcsec, got {min_separation!r}")
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != image.shape:
            raise ValueError(f"mask shape {mask.shape} differs from the image's {image.shape}")
    if not (np.isfinite(exclude_radius) and exclude_radius >= 0):
        raise ValueError(f"exclude_radius must be >= 0 arcsec, got {exclude_radius!r}")
    if exclude_radius > 0:
        gx, gy = (np.asarray(v) for v in frame.coordinates())
        far = np.hypot(gx, gy) >= exclude_radius
        mask = far if mask is None else mask & far
    r = max(1, int(np.ceil(min_separation / frame.pixel_scale)))
    rows, cols = np.nonzero(_local_maxima(image, r, mask))
    if len(rows) < n:
        raise ValueError(
            f"found {len(rows)} peaks separated by > {min_separation}\" , need {n}: give the "
            "image positions by hand or lower min_separation"
        )
    order = np.lexsort((cols, rows, -image[rows, cols]))[:n]  # value desc, then row, col
    rows, cols = rows[order], cols[order]
    ny, nx = image.shape
    fi = np.empty(n)
    fj = np.empty(n)
    for k, (i, j) in enumerate(zip(rows, cols, strict=True)):
        di = (_parabola_shift(image[i - 1, j], image[i, j], image[i + 1, j])
              if 0 < i < ny - 1 else 0.0)
        dj = (_parabola_shift(image[i, j - 1], image[i, j], image[i, j + 1])
              if 0 < j < nx - 1 else 0.0)
        fi[k], fj[k] = i + di, j + dj
    x, y = (np.asarray(v, dtype=np.float64) for v in frame.pixel_to_arcsec(fi, fj))
    angle = np.mod(np.arctan2(y - y.mean(), x - x.mean()) - np.arctan2(
        y[0] - y.mean(), x[0] - x.mean()), 2.0 * np.pi)
    label = np.argsort(angle, kind="stable")  # image 0 has angle 0: first
    return x[label], y[label]


def make_observation(
    data: Float[ArrayLike, "ny nx"],
    frame: PixelGrid,
    psf: GaussianPSF | PixelPSF,
    noise: NoiseModel,
    *,
    x_images: Sequence[float] | None = None,
    y_images: Sequence[float] | None = None,
    cutouts: Sequence[Cutout] | None = None,
    cutout_size: int = 40,
    min_cutout_size: int = 10,
    supersampling: int = 1,
    noise_map: np.ndarray | None = None,
    min_separation: float = DEFAULT_MIN_SEPARATION,
    z_lens: float | None = None,
    z_source: float | None = None,
    name: str = "",
    metadata: dict[str, Any] | None = None,
) -> Observation:
    """An :class:`Observation` of a user's image. Image positions not given are found by
    :func:`find_quasar_images` (both or neither of ``x_images``, ``y_images``); cutouts not
    given are made by :func:`~jaxcab.imaging.cutouts.make_cutouts` (``cutout_size`` down to
    ``min_cutout_size`` pixels)."""
    if (x_images is None) != (y_images is None):
        raise ValueError("give both x_images and y_images, or neither (found automatically)")
    if not isinstance(frame, PixelGrid):
        raise ValueError(f"frame must be a PixelGrid, got {type(frame).__name__}")
    if x_images is None:
        x_images, y_images = find_quasar_images(data, frame, 4, min_separation=min_separation)
    if cutouts is None:
        cutouts = make_cutouts(frame, x_images, y_images, size=cutout_size,
                               min_size=min_cutout_size)
    return Observation(
        data=data, frame=frame, psf=psf, noise=noise, x_images=x_images, y_images=y_images,
        cutouts=tuple(cutouts), supersampling=supersampling, noise_map=noise_map,
        z_lens=z_lens, z_source=z_source, name=name, metadata=dict(metadata or {}),
    )
