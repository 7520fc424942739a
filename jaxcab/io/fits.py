"""Science images from FITS files (astropy), and HST-like mock files for round trips.

What is read (:func:`read_fits_image`): the science image (counts/s, ``image[row=y, col=x]``
with row 0 the first FITS row, as :mod:`jaxcab.imaging.grid`), its header, and

- a :class:`~jaxcab.imaging.grid.PixelGrid`: the pixel scale (arcsec) from the WCS matrix
  (``CD`` or ``PC`` x ``CDELT``), ``sqrt|det|`` x 3600. Supported: square pixels (``|CD1_1|`` and
  ``|CD2_2|`` equal to ``pixel_tolerance``, relative) and pixel axes along RA/Dec (off-diagonal
  terms below ``rotation_tolerance`` radians of rotation), with either sign on each axis: the
  jaxcab ``x`` axis runs along the image columns and ``y`` along the rows, i.e. for the usual
  north-up, east-left image x points west and y north. Rotated images must be resampled first.
  The jaxcab origin is a chosen sky position: ``centre_pixel=(row, col)`` (0-based, fractional),
  ``centre_radec=(ra, dec)`` (degrees, through the WCS), ``centre="crpix"`` (the WCS reference
  pixel, where :func:`write_fits_image` puts the lens), or by default the frame centre;
  ``grid.origin`` is then the frame centre's position relative to it (arcsec).
- the exposure time: ``EXPTIME`` of the science or primary header, or ``exposure_time=``;
- the noise: ``background_rms=`` (a value), else the header keyword ``rms_keyword`` (default
  ``"BKG_RMS"``), and/or a per-pixel map from ``rms_hdu=`` (an rms map) or ``weight_hdu=``
  (inverse variance, rms = 1/sqrt(weight); weight 0 gives rms = inf, a masked pixel);
- the PSF: ``psf_hdu=`` -> :class:`~jaxcab.imaging.pixel_psf.PixelPSF`, supersampled by the
  header's ``PSFSUPER`` (or ``psf_supersampling=``, default 1).

Clear ``ValueError`` for: NaN/inf in the science image or maps, missing EXPTIME without a user
value, non-square or rotated pixels, no celestial WCS, shape mismatch between science image
and rms/weight map, negative rms or weights, a missing HDU.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from astropy.io import fits
from astropy.wcs import WCS

from jaxcab._atomic import atomic_path
from jaxcab.imaging.cutouts import Cutout
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel
from jaxcab.imaging.pixel_psf import PixelPSF
from jaxcab.imaging.psf import GaussianPSF
from jaxcab.mocks.mock import Mock
from jaxcab.observation import Observation, make_observation


@dataclasses.dataclass(frozen=True)
class FitsImage:
    """A science image read from FITS (see :func:`read_fits_image`).

    ``image`` ``(ny, nx)`` (counts/s), ``header`` (of the science HDU), ``grid``
    (:class:`PixelGrid` in arcsec around the chosen centre), ``wcs``, ``exposure_time`` (s),
    ``background_rms`` (counts/s or None), ``rms_map`` (``(ny, nx)`` counts/s or None),
    ``psf`` (:class:`PixelPSF` or None), ``centre_pixel`` ((row, col), 0-based, of the origin).
    """

    image: np.ndarray
    header: fits.Header
    grid: PixelGrid
    wcs: WCS
    exposure_time: float
    background_rms: float | None
    rms_map: np.ndarray | None
    psf: PixelPSF | None
    centre_pixel: tuple[float, float]


def _hdu(hdul: fits.HDUList, key, what: str):
    try:
        return hdul[key]
    except (KeyError, IndexError) as err:
        names = [h.name for h in hdul]
        raise ValueError(f"{what} HDU {key!r} not found; the file has HDUs {names}") from err


def _array(hdu, what: str) -> np.ndarray:
    if hdu.data is None:
        raise ValueError(f"{what} HDU {hdu.name!r} holds no data")
    data = np.asarray(hdu.data, dtype=np.float64)
    if data.ndim != 2:
        raise ValueError(f"{what} HDU {hdu.name!r} must be a 2-D image, got shape {data.shape}")
    bad = ~np.isfinite(data)
    if bad.any():
        raise ValueError(f"{what} HDU {hdu.name!r} has {int(bad.sum())} NaN/inf pixels")
    return data


def pixel_scale_from_wcs(
    wcs: WCS, *, pixel_tolerance: float = 1e-6, rotation_tolerance: float = 1e-3
) -> float:
    """Pixel side (arcsec) of a celestial WCS with square pixels aligned with RA/Dec.

    Raises ``ValueError`` when ``|m11|`` and ``|m22|`` differ by more than
    ``pixel_tolerance`` (relative), or the off-diagonal terms rotate the axes by more than
    ``rotation_tolerance`` radians.
    """
    if not wcs.has_celestial:
        raise ValueError("the science HDU has no celestial WCS (CTYPE RA---/DEC--)")
    m = np.asarray(wcs.celestial.pixel_scale_matrix, dtype=float) * 3600.0  # arcsec / pixel
    a, b = abs(m[0, 0]), abs(m[1, 1])
    if not (a > 0 and b > 0):
        raise ValueError(f"degenerate WCS pixel matrix (arcsec/pixel): {m.tolist()}")
    if abs(a - b) > pixel_tolerance * max(a, b):
        raise ValueError(
            f"pixels are not square: {a:.6g} x {b:.6g} arcsec (relative tolerance "
            f"{pixel_tolerance}); resample the image to square pixels"
        )
    rotation = max(abs(m[0, 1]), abs(m[1, 0])) / max(a, b)
    if rotation > rotation_tolerance:
        raise ValueError(
            f"the WCS is rotated by ~{np.degrees(np.arctan(rotation)):.4g} deg relative to the "
            f"pixel axes (tolerance {rotation_tolerance} rad); only images with pixel axes along "
            "RA/Dec are supported: resample (e.g. drizzle) to a north-up frame first"
        )
    # 12 significant digits (far below any WCS's accuracy): a scale written from a float
    # reads back as that float, so a written grid reads back equal (and fits compile once)
    return float(f"{np.sqrt(abs(np.linalg.det(m))):.12g}")


def _keyword(headers, name: str):
    for h in headers:
        if name in h:
            return h[name]
    return None


def read_fits_image(
    path: str | Path,
    hdu: int | str = "SCI",
    *,
    centre: str | None = None,
    centre_pixel: tuple[float, float] | None = None,
    centre_radec: tuple[float, float] | None = None,
    exposure_time: float | None = None,
    background_rms: float | None = None,
    rms_keyword: str = "BKG_RMS",
    rms_hdu: int | str | None = None,
    weight_hdu: int | str | None = None,
    psf_hdu: int | str | None = None,
    psf_supersampling: int | None = None,
    pixel_tolerance: float = 1e-6,
    rotation_tolerance: float = 1e-3,
) -> FitsImage:
    """Read a science image and its calibration from a FITS file (see the module docstring).

    ``hdu``: the science HDU (index or EXTNAME; ``"SCI"`` falls back to the primary HDU when
    there is no SCI extension). At most one of ``centre="crpix"``, ``centre_pixel``,
    ``centre_radec`` selects the origin (default: the frame centre).
    """
    if sum(c is not None for c in (centre, centre_pixel, centre_radec)) > 1:
        raise ValueError("give at most one of centre, centre_pixel and centre_radec")
    if centre is not None and centre != "crpix":
        raise ValueError(f"centre must be None or 'crpix', got {centre!r}")
    if rms_hdu is not None and weight_hdu is not None:
        raise ValueError("give at most one of rms_hdu and weight_hdu")
    with fits.open(path) as hdul:
        if hdu == "SCI" and "SCI" not in hdul:
            hdu = 0
        sci = _hdu(hdul, hdu, "science")
        image = _array(sci, "science")
        header = sci.header.copy()
        headers = (header, hdul[0].header)
        wcs = WCS(header)
        scale = pixel_scale_from_wcs(
            wcs, pixel_tolerance=pixel_tolerance, rotation_tolerance=rotation_tolerance
        )

        if exposure_time is None:
            exposure_time = _keyword(headers, "EXPTIME")
            if exposure_time is None:
                raise ValueError(
                    "no EXPTIME in the science or primary header: pass exposure_time= (s)"
                )
        exposure_time = float(exposure_time)
        if not (np.isfinite(exposure_time) and exposure_time > 0):
            raise ValueError(f"exposure time must be > 0 s, got {exposure_time!r}")

        if background_rms is None and rms_keyword:
            background_rms = _keyword(headers, rms_keyword)
        if background_rms is not None:
            background_rms = float(background_rms)
            if not (np.isfinite(background_rms) and background_rms > 0):
                raise ValueError(f"background rms must be > 0, got {background_rms!r}")

        rms_map = None
        if rms_hdu is not None or weight_hdu is not None:
            key, what = (rms_hdu, "rms") if rms_hdu is not None else (weight_hdu, "weight")
            noise = _array(_hdu(hdul, key, what), what)
            if noise.shape != image.shape:
                raise ValueError(
                    f"{what} map shape {noise.shape} differs from the science image {image.shape}"
                )
            if np.any(noise < 0):
                raise ValueError(f"{what} map has negative values")
            if what == "rms":
                rms_map = noise
            else:
                with np.errstate(divide="ignore"):
                    rms_map = np.where(noise > 0, 1.0 / np.sqrt(noise), np.inf)

        psf = None
        if psf_hdu is not None:
            phdu = _hdu(hdul, psf_hdu, "PSF")
            s = psf_supersampling or int(phdu.header.get("PSFSUPER", 1))
            psf = PixelPSF(_array(phdu, "PSF"), s)

    ny, nx = image.shape
    if centre == "crpix":
        col, row = (float(v) - 1.0 for v in wcs.celestial.wcs.crpix)
    elif centre_radec is not None:
        col, row = (float(v) for v in wcs.celestial.world_to_pixel_values(*centre_radec))
    elif centre_pixel is not None:
        row, col = (float(v) for v in centre_pixel)
    else:
        row, col = 0.5 * (ny - 1), 0.5 * (nx - 1)
    origin = ((0.5 * (nx - 1) - col) * scale, (0.5 * (ny - 1) - row) * scale)
    grid = PixelGrid(nx, ny, scale, origin)
    return FitsImage(
        image, header, grid, wcs, exposure_time, background_rms, rms_map, psf, (row, col)
    )


def write_fits_image(
    path: str | Path,
    image: np.ndarray,
    grid: PixelGrid,
    *,
    exposure_time: float,
    centre_radec: tuple[float, float] = (150.0, 2.0),
    background_rms: float | None = None,
    rms_map: np.ndarray | None = None,
    psf: PixelPSF | None = None,
    header: dict | None = None,
    overwrite: bool = False,
) -> None:
    """Write a mock as an HST-like FITS file: an empty primary HDU (EXPTIME), a ``SCI``
    extension (counts/s, ``BUNIT='ELECTRONS/S'``, EXPTIME, a north-up east-left TAN WCS with the
    jaxcab origin (0, 0), e.g. the lens centre, at ``centre_radec`` (deg) = CRPIX, and
    ``BKG_RMS`` if given), an ``RMS`` extension (if ``rms_map``) and a ``PSF`` extension (if
    ``psf``, with ``PSFSUPER``). ``header``: extra SCI keywords. Read it back with
    ``read_fits_image(path, centre="crpix", rms_hdu="RMS", psf_hdu="PSF")``.
    """
    image = np.asarray(image, dtype=np.float64)
    if image.shape != grid.shape:
        raise ValueError(f"image shape {image.shape} differs from the grid's {grid.shape}")
    if not np.all(np.isfinite(image)):
        raise ValueError("image has NaN/inf pixels")
    if not (np.isfinite(exposure_time) and exposure_time > 0):
        raise ValueError(f"exposure_time must be > 0 s, got {exposure_time!r}")
    if not grid.aligned:  # the header below writes an unrotated CD matrix
        raise ValueError(f"writing FITS needs an aligned grid, got orientation {grid.orientation}")
    d = grid.pixel_scale
    ny, nx = grid.shape
    # 0-based pixel of the jaxcab origin; FITS pixels are 1-based
    col0 = 0.5 * (nx - 1) - grid.origin[0] / d
    row0 = 0.5 * (ny - 1) - grid.origin[1] / d
    sci = fits.Header()
    sci.update(
        BUNIT="ELECTRONS/S",
        EXPTIME=float(exposure_time),
        CTYPE1="RA---TAN",
        CTYPE2="DEC--TAN",
        CUNIT1="deg",
        CUNIT2="deg",
        CRPIX1=col0 + 1.0,
        CRPIX2=row0 + 1.0,
        CRVAL1=float(centre_radec[0]),
        CRVAL2=float(centre_radec[1]),
        CD1_1=-d / 3600.0,
        CD1_2=0.0,
        CD2_1=0.0,
        CD2_2=d / 3600.0,
    )
    if background_rms is not None:
        sci["BKG_RMS"] = (float(background_rms), "background rms (counts/s)")
    for key, value in (header or {}).items():
        sci[key] = value
    primary = fits.PrimaryHDU()
    primary.header.update(EXPTIME=float(exposure_time), TELESCOP="jaxcab mock")
    hdus = [primary, fits.ImageHDU(image, sci, name="SCI")]
    if rms_map is not None:
        rms_map = np.asarray(rms_map, dtype=np.float64)
        if rms_map.shape != image.shape:
            raise ValueError(f"rms_map shape {rms_map.shape} differs from the image's")
        hdus.append(fits.ImageHDU(rms_map, fits.Header({"BUNIT": "ELECTRONS/S"}), name="RMS"))
    if psf is not None:
        kernel = np.asarray(psf.kernel, dtype=np.float64)
        hdus.append(
            fits.ImageHDU(kernel, fits.Header({"PSFSUPER": psf.supersampling_factor}), name="PSF")
        )
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} already exists (pass overwrite=True to replace it)")
    with atomic_path(path) as tmp:  # a killed write leaves no half file
        fits.HDUList(hdus).writeto(tmp)


# ------------------------------------------------------------------------------- observations
#: BUNIT values read as a count rate (case and spaces ignored) and as total counts.
RATE_UNITS = ("ELECTRONS/S", "ELECTRON/S", "E/S", "E-/S", "COUNTS/S", "COUNT/S", "CPS", "DN/S")
COUNT_UNITS = ("ELECTRONS", "ELECTRON", "E", "E-", "COUNTS", "COUNT", "DN")


def _image_units(header, units: str | None) -> str:
    """"rate" or "counts" from ``units`` (user) or the header's BUNIT (absent: rate)."""
    if units is not None:
        if units not in ("rate", "counts"):
            raise ValueError(f"units must be None, 'rate' or 'counts', got {units!r}")
        return units
    bunit = str(header.get("BUNIT", "ELECTRONS/S")).upper().replace(" ", "")
    if bunit in RATE_UNITS:
        return "rate"
    if bunit in COUNT_UNITS:
        return "counts"
    raise ValueError(
        f"unknown science image unit BUNIT={header.get('BUNIT')!r}: expected a count rate "
        f"{RATE_UNITS} or counts {COUNT_UNITS}; pass units='rate' or units='counts'"
    )


def _table(hdul: fits.HDUList, name: str, columns: tuple[str, ...]):
    if name not in hdul:
        return None
    data = hdul[name].data
    if data is None or any(c not in data.names for c in columns):
        raise ValueError(f"{name} table needs columns {columns}, has "
                         f"{None if data is None else data.names}")
    return {c: np.asarray(data[c]) for c in columns}


def read_observation(
    path: str | Path,
    hdu: int | str = "SCI",
    *,
    centre: str | None = "crpix",
    centre_pixel: tuple[float, float] | None = None,
    centre_radec: tuple[float, float] | None = None,
    x_images=None,
    y_images=None,
    cutouts=None,
    cutout_size: int = 40,
    supersampling: int | None = None,
    psf_sigma: float | None = None,
    units: str | None = None,
    z_lens: float | None = None,
    z_source: float | None = None,
    **read_options,
):
    """An :class:`~jaxcab.observation.Observation` from a FITS file (see :func:`read_fits_image`
    for the science image, WCS, exposure time, noise and PSF options).

    - origin: ``centre="crpix"`` (default: where :func:`write_observation` puts the lens),
      or ``centre_pixel=(row, col)`` / ``centre_radec=(ra, dec)`` (deg), or ``centre=None``
      (the frame centre);
    - units: BUNIT a count rate (``RATE_UNITS``, or absent) is used as is; counts
      (``COUNT_UNITS``) are divided by the exposure time (also the rms map and background
      rms); anything else raises unless ``units="rate"`` or ``"counts"`` says what it is;
    - noise: the ``RMS`` (or ``rms_hdu=``/``weight_hdu=``) map if any, and the background rms
      (``background_rms=``, header ``BKG_RMS``); without a map the background rms is needed;
      with a map and no background rms, the NoiseModel gets the median finite rms (the map
      is what the likelihood uses);
    - PSF: the ``PSF`` extension (or ``psf_hdu=``) -> PixelPSF, else a Gaussian of
      ``psf_sigma=`` (arcsec) or the header's ``PSFSIGMA`` (with ``PSFTRUNC``);
    - quasar images: ``x_images``/``y_images`` (arcsec in the chosen frame), else an
      ``IMAGES`` table (columns ``ROW``, ``COL``: 0-based fractional pixels), else found
      automatically (:func:`~jaxcab.observation.find_quasar_images`);
    - cutouts: given, else a ``CUTOUTS`` table (``ROW0``, ``COL0``, ``NY``, ``NX``), else the
      paper's rule at ``cutout_size``; supersampling: given, header ``SUPERSAM``, or 1;
      redshifts: given or header ``ZLENS``, ``ZSOURCE``.
    """

    with fits.open(path) as hdul:
        names = [h.name for h in hdul]
        for key, name in (("rms_hdu", "RMS"), ("psf_hdu", "PSF")):
            if key not in read_options and name in names and not (
                    key == "rms_hdu" and read_options.get("weight_hdu") is not None):
                read_options[key] = name
        images_table = _table(hdul, "IMAGES", ("ROW", "COL"))
        cutouts_table = _table(hdul, "CUTOUTS", ("ROW0", "COL0", "NY", "NX"))
        sci_header = hdul[hdu if hdu != "SCI" or "SCI" in hdul else 0].header.copy()
        primary = hdul[0].header.copy()
    kind = _image_units(sci_header, units)
    if centre_pixel is not None or centre_radec is not None:
        centre = None
    img = read_fits_image(path, hdu, centre=centre, centre_pixel=centre_pixel,
                          centre_radec=centre_radec, **read_options)
    scale = 1.0 / img.exposure_time if kind == "counts" else 1.0
    data = img.image * scale
    rms_map = None if img.rms_map is None else img.rms_map * scale
    bkg = None if img.background_rms is None else img.background_rms * scale
    if bkg is None:
        if rms_map is None:
            raise ValueError(
                "no noise level: give background_rms= (or a BKG_RMS header keyword) or an rms "
                "or weight map (rms_hdu=, weight_hdu=)"
            )
        bkg = float(np.median(rms_map[np.isfinite(rms_map)]))
    noise = NoiseModel(bkg, img.exposure_time)

    psf = img.psf
    if psf is None:
        sigma = psf_sigma if psf_sigma is not None else _keyword((sci_header, primary),
                                                                  "PSFSIGMA")
        if sigma is None:
            raise ValueError("no PSF: the file has no PSF extension (psf_hdu=) and no PSFSIGMA "
                             "keyword; give psf_sigma= (arcsec) for a Gaussian PSF")
        trunc = _keyword((sci_header, primary), "PSFTRUNC")
        psf = GaussianPSF(float(sigma), 5.0 if trunc is None else float(trunc))

    if (x_images is None) != (y_images is None):
        raise ValueError("give both x_images and y_images, or neither")
    if x_images is None and images_table is not None:
        x_images, y_images = (np.asarray(v, dtype=float) for v in img.grid.pixel_to_arcsec(
            images_table["ROW"].astype(float), images_table["COL"].astype(float)))
    if cutouts is None and cutouts_table is not None:
        cutouts = tuple(Cutout(int(r), int(c), int(h), int(w)) for r, c, h, w in zip(
            *(cutouts_table[k] for k in ("ROW0", "COL0", "NY", "NX")), strict=True))
    if supersampling is None:
        supersampling = _keyword((sci_header, primary), "SUPERSAM")
        supersampling = 1 if supersampling is None else supersampling
        if isinstance(supersampling, bool) or not isinstance(supersampling, int) \
                or supersampling < 1:
            raise ValueError(f"{path}: header SUPERSAM must be an integer >= 1, got "
                             f"{supersampling!r}")
    z_lens = z_lens if z_lens is not None else _keyword((sci_header, primary), "ZLENS")
    z_source = z_source if z_source is not None else _keyword((sci_header, primary), "ZSOURCE")
    return make_observation(
        data, img.grid, psf, noise, x_images=x_images, y_images=y_images, cutouts=cutouts,
        cutout_size=cutout_size, supersampling=supersampling, noise_map=rms_map,
        z_lens=z_lens, z_source=z_source, name=str(Path(path).name),
        metadata={"path": str(path), "centre_pixel": img.centre_pixel, "units": kind},
    )


def write_observation(
    path: str | Path,
    obs,
    *,
    centre_radec: tuple[float, float] = (150.0, 2.0),
    write_rms: bool | None = None,
    overwrite: bool = False,
) -> None:
    """Write an :class:`~jaxcab.observation.Observation` or a :class:`~jaxcab.mocks.Mock` as an
    HST-like FITS file (:func:`write_fits_image`: SCI with the origin at CRPIX =
    ``centre_radec``, EXPTIME and BKG_RMS; RMS; PSF or PSFSIGMA/PSFTRUNC keywords), with
    SUPERSAM, ZLENS/ZSOURCE, an ``IMAGES`` table (0-based ROW, COL of the quasar images and
    their RA, DEC) and a ``CUTOUTS`` table. ``write_rms``: write an RMS map. Default: an
    observation's own map if it has one; none for a mock (its noise is exactly BKG_RMS +
    EXPTIME, so reading the file back fits as the mock does); ``True``: the observation's
    :attr:`~jaxcab.observation.Observation.noise_rms`, a mock's ``noise_map``.
    :func:`read_observation` reads it back."""

    if isinstance(obs, Mock):
        rms = obs.noise_map if write_rms else None
        obs = Observation.from_mock(obs, keep_truth=False)
    elif isinstance(obs, Observation):
        rms = obs.noise_map if write_rms in (None, True) else None
        if write_rms and rms is None:
            rms = obs.noise_rms
    else:
        raise ValueError(f"write_observation needs an Observation or a Mock, got "
                         f"{type(obs).__name__}")
    extra = {"SUPERSAM": obs.supersampling}
    if isinstance(obs.psf, GaussianPSF):
        extra.update(PSFSIGMA=float(obs.psf.sigma), PSFTRUNC=float(obs.psf.truncation))
    for key, z in (("ZLENS", obs.z_lens), ("ZSOURCE", obs.z_source)):
        if z is not None:
            extra[key] = float(z)
    write_fits_image(
        path, obs.data, obs.frame, exposure_time=float(obs.noise.t_exp),
        centre_radec=centre_radec, background_rms=float(obs.noise.sigma_bkg), rms_map=rms,
        psf=obs.psf if not isinstance(obs.psf, GaussianPSF) else None, header=extra,
        overwrite=overwrite,
    )
    i, j = (np.asarray(v, dtype=float) for v in obs.frame.arcsec_to_pixel(obs.x_images,
                                                                          obs.y_images))
    with fits.open(path, mode="update") as hdul:
        wcs = WCS(hdul["SCI"].header).celestial
        ra, dec = wcs.pixel_to_world_values(j, i)
        hdul.append(fits.BinTableHDU.from_columns([
            fits.Column("ROW", "D", array=i), fits.Column("COL", "D", array=j),
            fits.Column("RA", "D", unit="deg", array=np.asarray(ra)),
            fits.Column("DEC", "D", unit="deg", array=np.asarray(dec)),
        ], name="IMAGES"))
        c = obs.cutouts
        hdul.append(fits.BinTableHDU.from_columns([
            fits.Column(k, "K", array=np.array([getattr(cu, a) for cu in c]))
            for k, a in (("ROW0", "row0"), ("COL0", "col0"), ("NY", "ny"), ("NX", "nx"))
        ], name="CUTOUTS"))
