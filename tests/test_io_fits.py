"""FITS in and out (jaxcab.io.fits): exact write -> read round trip, WCS handling, clear errors."""

from __future__ import annotations

import numpy as np
import pytest
from astropy.io import fits

import jaxcab  # noqa: F401  (float64)
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.pixel_psf import PixelPSF
from jaxcab.io.fits import read_fits_image, write_fits_image

GRID = PixelGrid(36, 30, 0.04, (0.113, -0.071))  # lens off the frame centre


@pytest.fixture
def mock(rng, tmp_path):
    image = rng.normal(0.0, 0.01, GRID.shape) + 0.5
    rms = rng.uniform(0.005, 0.02, GRID.shape)
    kernel = rng.uniform(0.1, 1.0, (15, 15))
    psf = PixelPSF(kernel, 3)
    path = tmp_path / "mock.fits"
    write_fits_image(
        path,
        image,
        GRID,
        exposure_time=2200.0,
        centre_radec=(150.1, 2.2),
        background_rms=0.006,
        rms_map=rms,
        psf=psf,
    )
    return path, image, rms, psf


def test_round_trip_is_exact(mock):
    path, image, rms, psf = mock
    data = read_fits_image(path, centre="crpix", rms_hdu="RMS", psf_hdu="PSF")
    np.testing.assert_array_equal(data.image, image)
    np.testing.assert_array_equal(data.rms_map, rms)
    np.testing.assert_array_equal(data.psf.kernel, psf.kernel)
    assert data.psf.supersampling_factor == 3
    assert data.exposure_time == 2200.0 and data.background_rms == 0.006
    assert data.grid.shape == GRID.shape
    assert data.grid.pixel_scale == pytest.approx(GRID.pixel_scale, rel=1e-14)
    np.testing.assert_allclose(data.grid.origin, GRID.origin, rtol=0, atol=1e-14)
    np.testing.assert_allclose(data.grid.coordinates(), GRID.coordinates(), rtol=0, atol=1e-13)


def test_centre_choices(mock):
    path, *_ = mock
    # the lens position on the sky, through the WCS: the same origin (TAN projection, ~1e-10")
    by_radec = read_fits_image(path, centre_radec=(150.1, 2.2))
    np.testing.assert_allclose(by_radec.grid.origin, GRID.origin, rtol=0, atol=1e-9)
    # default: the frame centre
    assert read_fits_image(path).grid.origin == (0.0, 0.0)
    # an explicit pixel: x, y of that pixel's centre are 0
    g = read_fits_image(path, centre_pixel=(4.0, 7.0)).grid
    np.testing.assert_allclose(g.pixel_to_arcsec(4, 7), (0.0, 0.0), atol=1e-14)
    # the grid's y runs along rows: north (Dec) up for this north-up file
    x, y = g.pixel_to_arcsec(10.0, 7.0)
    assert float(y) > 0 and abs(float(x)) < 1e-14


def test_weight_map_and_user_values(mock, tmp_path):
    path, image, rms, _ = mock
    with fits.open(path) as hdul:
        hdul.append(fits.ImageHDU(1.0 / rms**2, name="WHT"))
        hdul["WHT"].data[0, 0] = 0.0
        hdul.writeto(tmp_path / "wht.fits")
    data = read_fits_image(
        tmp_path / "wht.fits", weight_hdu="WHT", background_rms=0.01, exposure_time=100.0
    )
    np.testing.assert_allclose(data.rms_map.ravel()[1:], rms.ravel()[1:], rtol=1e-14)
    assert data.rms_map[0, 0] == np.inf
    assert data.background_rms == 0.01 and data.exposure_time == 100.0


def _edit(path, out, fn):
    with fits.open(path) as hdul:
        fn(hdul)
        hdul.writeto(out)
    return out


@pytest.mark.parametrize(
    "edit, kwargs, match",
    [
        (
            lambda h: [hdr.remove("EXPTIME") for hdr in (h[0].header, h["SCI"].header)],
            {},
            "EXPTIME",
        ),
        (lambda h: h["SCI"].header.update(CD2_2=h["SCI"].header["CD2_2"] * 1.01), {}, "not square"),
        (lambda h: h["SCI"].header.update(CD1_2=0.1 * h["SCI"].header["CD2_2"]), {}, "rotated"),
        (
            lambda h: h.__setitem__("RMS", fits.ImageHDU(np.ones((3, 3)), name="RMS")),
            {"rms_hdu": "RMS"},
            "shape",
        ),
        (lambda h: h["SCI"].data.__setitem__((2, 3), np.nan), {}, "NaN"),
        (lambda h: h["RMS"].data.__setitem__((2, 3), -1.0), {"rms_hdu": "RMS"}, "negative"),
        (lambda h: None, {"psf_hdu": "NOPE"}, "not found"),
        (lambda h: [h["SCI"].header.remove(k) for k in ("CTYPE1", "CTYPE2")], {}, "celestial WCS"),
        (lambda h: None, {"centre": "crpix", "centre_pixel": (1, 1)}, "at most one"),
    ],
)
def test_broken_files(mock, tmp_path, edit, kwargs, match):
    path, *_ = mock
    broken = _edit(path, tmp_path / "broken.fits", edit)
    with pytest.raises(ValueError, match=match):
        read_fits_image(broken, **kwargs)


def test_write_checks(tmp_path):
    with pytest.raises(ValueError, match="grid"):
        write_fits_image(tmp_path / "a.fits", np.zeros((3, 3)), GRID, exposure_time=1.0)
    with pytest.raises(ValueError, match="exposure_time"):
        write_fits_image(tmp_path / "a.fits", np.zeros(GRID.shape), GRID, exposure_time=0.0)
