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
    write_fits_image(tmp_path / "b.fits", np.zeros(GRID.shape), GRID, exposure_time=1.0)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        write_fits_image(tmp_path / "b.fits", np.zeros(GRID.shape), GRID, exposure_time=1.0)
    write_fits_image(tmp_path / "b.fits", np.ones(GRID.shape), GRID, exposure_time=1.0,
                     overwrite=True)
    assert [p.name for p in tmp_path.iterdir()] == ["b.fits"]  # atomic: no temporary left
    with pytest.raises(ValueError, match="grid"):
        write_fits_image(tmp_path / "a.fits", np.zeros((3, 3)), GRID, exposure_time=1.0)
    with pytest.raises(ValueError, match="exposure_time"):
        write_fits_image(tmp_path / "a.fits", np.zeros(GRID.shape), GRID, exposure_time=0.0)


# ------------------------------------------------------------------------------ observations
def _observation(rng, psf=None, noise_map=False):
    from jaxcab.imaging.noise import NoiseModel
    from jaxcab.imaging.psf import GaussianPSF
    from jaxcab.observation import make_observation

    frame = PixelGrid(40, 40, 0.05)
    xx, yy = (np.asarray(a) for a in frame.coordinates())
    xs, ys = np.array([0.6, -0.4, -0.5, 0.3]), np.array([0.2, 0.55, -0.35, -0.6])
    img = sum(a * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * 0.06**2))
              for a, x, y in zip((4.0, 3.0, 2.0, 1.0), xs, ys, strict=True))
    img = img + rng.normal(0.0, 0.01, frame.shape)
    rms = rng.uniform(0.01, 0.02, frame.shape) if noise_map else None
    return make_observation(img, frame, psf or GaussianPSF(0.06, 4.0), NoiseModel(0.01, 900.0),
                            x_images=xs + 0.003, y_images=ys - 0.002, cutout_size=10,
                            supersampling=3, noise_map=rms, z_lens=0.5, z_source=2.0)


@pytest.mark.parametrize("pixel_psf, noise_map", [(False, False), (True, True)])
def test_observation_round_trip_is_exact(rng, tmp_path, pixel_psf, noise_map):
    from jaxcab.io.fits import read_observation, write_observation

    psf = PixelPSF(rng.uniform(0.1, 1.0, (9, 9)), 3) if pixel_psf else None
    obs = _observation(rng, psf, noise_map)
    write_observation(tmp_path / "obs.fits", obs)
    back = read_observation(tmp_path / "obs.fits")
    np.testing.assert_array_equal(back.data, obs.data)
    assert back.frame == obs.frame and back.cutouts == obs.cutouts
    np.testing.assert_allclose(back.x_images, obs.x_images, rtol=0, atol=1e-14)
    np.testing.assert_allclose(back.y_images, obs.y_images, rtol=0, atol=1e-14)
    assert float(back.noise.sigma_bkg) == 0.01 and float(back.noise.t_exp) == 900.0
    assert (back.supersampling, back.z_lens, back.z_source) == (3, 0.5, 2.0)
    assert type(back.psf) is type(obs.psf)
    if pixel_psf:
        # PixelPSF re-normalises the read kernel: equal to rounding (1 ulp)
        np.testing.assert_allclose(back.psf.kernel, obs.psf.kernel, rtol=1e-15, atol=0)
        np.testing.assert_array_equal(back.noise_map, obs.noise_map)
    else:
        assert float(back.psf.sigma) == 0.06 and back.psf.truncation == 4.0
        assert back.noise_map is None
    # the IMAGES table also holds the sky positions of the images
    with fits.open(tmp_path / "obs.fits") as h:
        ra, dec = h["IMAGES"].data["RA"], h["IMAGES"].data["DEC"]
    again = read_observation(tmp_path / "obs.fits", centre=None)  # origin: the frame centre
    np.testing.assert_allclose(again.x_images - again.frame.origin[0], obs.x_images, atol=1e-12)
    from astropy.wcs import WCS

    with fits.open(tmp_path / "obs.fits") as h:
        col, row = WCS(h["SCI"].header).celestial.world_to_pixel_values(ra, dec)
    x, y = obs.frame.pixel_to_arcsec(row, col)
    np.testing.assert_allclose(x, obs.x_images, atol=1e-9)
    np.testing.assert_allclose(y, obs.y_images, atol=1e-9)


def test_observation_reading_options(rng, tmp_path):
    from jaxcab.io.fits import read_observation, write_observation

    obs = _observation(rng)
    write_observation(tmp_path / "obs.fits", obs)
    # a file of total counts is converted to counts/s
    def to_counts(h):
        h["SCI"].data = h["SCI"].data * 900.0
        h["SCI"].header["BUNIT"] = "ELECTRONS"
        h["SCI"].header["BKG_RMS"] = 0.01 * 900.0
    counts = _edit(tmp_path / "obs.fits", tmp_path / "counts.fits", to_counts)
    back = read_observation(counts)
    np.testing.assert_allclose(back.data, obs.data, rtol=1e-14, atol=1e-17)
    assert float(back.noise.sigma_bkg) == pytest.approx(0.01, rel=1e-14)
    # without IMAGES and CUTOUTS tables the images are found and the cutouts made
    bare = _edit(tmp_path / "obs.fits", tmp_path / "bare.fits",
                 lambda h: [h.remove(h[n]) for n in ("IMAGES", "CUTOUTS")])
    found = read_observation(bare, cutout_size=10)
    np.testing.assert_allclose(found.x_images, obs.x_images, atol=0.01)
    assert found.cutouts == obs.cutouts
    # the user's values win
    user = read_observation(tmp_path / "obs.fits", psf_sigma=0.07, supersampling=1,
                            z_lens=0.3, x_images=obs.x_images, y_images=obs.y_images)
    assert float(user.psf.sigma) == 0.07  # the header's PSFSIGMA is only a default
    assert (user.supersampling, user.z_lens) == (1, 0.3)


@pytest.mark.parametrize(
    "edit, kwargs, match",
    [
        (lambda h: h["SCI"].header.update(BUNIT="MJy/sr"), {}, "unknown science image unit"),
        (lambda h: h["SCI"].header.remove("BKG_RMS"), {}, "no noise level"),
        (lambda h: h["SCI"].header.remove("PSFSIGMA"), {}, "no PSF"),
        (lambda h: h.__setitem__("IMAGES", fits.BinTableHDU.from_columns(
            [fits.Column("X", "D", array=np.zeros(4))], name="IMAGES")), {}, "IMAGES table"),
        (lambda h: h["CUTOUTS"].data.__setitem__("NY", np.full(4, 30)), {}, "overlap|off"),
        (lambda h: h["IMAGES"].data.__setitem__("ROW", np.full(4, 99.0)), {}, "off the frame"),
        (lambda h: None, {"x_images": [0.0] * 4}, "both x_images"),
        (lambda h: None, {"units": "Jy"}, "units must be"),
        (lambda h: h["SCI"].header.update(ZLENS=3.0), {}, "below z_source"),
        (lambda h: h["SCI"].header.update(SUPERSAM=0), {}, "SUPERSAM must be an integer >= 1"),
        (lambda h: h["SCI"].header.update(SUPERSAM=2.5), {}, "SUPERSAM must be an integer"),
    ],
)
def test_broken_observation_files(rng, tmp_path, edit, kwargs, match):
    from jaxcab.io.fits import read_observation, write_observation

    write_observation(tmp_path / "obs.fits", _observation(rng))
    broken = _edit(tmp_path / "obs.fits", tmp_path / "broken.fits", edit)
    with pytest.raises(ValueError, match=match):
        read_observation(broken, **kwargs)
