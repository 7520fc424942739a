"""make_mock, the Mock container and its storage (small frames to keep CI fast)."""

import numpy as np
import pytest

from jaxcab.lensing import magnification
from jaxcab.mocks import Mock, make_mock, suite_specs
from jaxcab.mocks.configuration import classify_configuration

SMALL = dict(theta_E=1.5, n_pix=90, cutout_size=24, supersampling=1)


@pytest.fixture(scope="module")
def baseline():
    return make_mock("baseline", "cross", 400.0, seed=3, **SMALL)


@pytest.fixture(scope="module")
def subhalo():
    return make_mock("subhalo", None, 400.0, seed=5, **SMALL)


def test_baseline_mock_truth(baseline):
    m = baseline
    t = m.truth
    assert t.x_images.shape == (4,) and len(m.cutouts) == 4
    assert t.configuration == "cross"
    assert classify_configuration(t.x_images, t.y_images) == "cross"
    # P_min within 5% of its target; P_tot of every cutout at least P_min
    assert abs(m.p_min / 400.0 - 1) < 0.05
    assert np.all(t.p_tot >= m.p_min * (1 - 1e-12))
    # the images map back to the source; finite-source |mu| close to the point value
    beta_x, beta_y = (np.asarray(v) for v in (m.smooth_lens.deflection(t.x_images, t.y_images)))
    np.testing.assert_allclose(t.x_images - beta_x, t.beta[0], atol=1e-8)
    np.testing.assert_allclose(t.y_images - beta_y, t.beta[1], atol=1e-8)
    mu = np.asarray(magnification(m.smooth_lens, t.x_images, t.y_images))
    np.testing.assert_allclose(t.magnification, np.abs(mu), rtol=1e-2)
    np.testing.assert_allclose(t.point_magnification, mu, rtol=1e-12)
    # no subhalo: observed == smooth; flux ratios consistent with magnifications
    np.testing.assert_array_equal(t.observed_log_flux_ratios, t.log_flux_ratios)
    lm = np.log(t.magnification)
    np.testing.assert_allclose(t.log_flux_ratios[:3], lm[0] - lm[1:], rtol=1e-12)
    # CAB truth: mu = lambda_rad lambda_tan
    cab = t.curved_arc
    np.testing.assert_allclose(cab.lambda_rad * cab.lambda_tan, mu, rtol=1e-8)
    # the data: noisy around the model with the stated noise map
    resid = (m.data - m.model) / m.noise_map
    assert abs(np.std(resid) - 1) < 0.05 and abs(np.mean(resid)) < 0.05
    np.testing.assert_allclose(m.model, m.arc_model + m.point_source_model, atol=1e-12)
    # each quasar sits in its own cutout
    for k, c in enumerate(m.cutouts):
        i, j = m.frame.arcsec_to_pixel(t.x_images[k], t.y_images[k])
        assert c.contains_pixel(int(np.round(i)), int(np.round(j)))


def test_mock_is_reproducible(baseline):
    again = make_mock("baseline", "cross", 400.0, seed=3, **SMALL)
    np.testing.assert_array_equal(again.data, baseline.data)
    np.testing.assert_array_equal(again.truth.log_flux_ratios, baseline.truth.log_flux_ratios)


def test_subhalo_changes_only_its_image(subhalo):
    t = subhalo.truth
    k = t.subhalo.image_index
    dm = np.log(t.observed_magnification) - np.log(t.magnification)
    others = np.delete(np.abs(dm), k)
    assert abs(dm[k]) > 0.05  # theta_10 disk: a ~10% point-source perturbation
    assert np.all(others < 0.2 * abs(dm[k]))
    assert not np.allclose(t.observed_log_flux_ratios, t.log_flux_ratios)


def test_save_load_pixel_psf(tmp_path, subhalo):
    import dataclasses

    from jaxcab.imaging.pixel_psf import PixelPSF

    k = np.outer([1.0, 3.0, 5.0, 3.0, 1.0], [1.0, 2.0, 4.0, 2.0, 1.0])
    k[0, 1] += 0.5  # not symmetric: a transposed or flipped kernel would not compare equal
    m = dataclasses.replace(subhalo, psf=PixelPSF(k, supersampling_factor=1))
    back = Mock.load(m.save(tmp_path / "pix.npz"))
    assert isinstance(back.psf, PixelPSF) and back.psf.supersampling_factor == 1
    np.testing.assert_allclose(np.asarray(back.psf.kernel), np.asarray(m.psf.kernel),
                               rtol=1e-15, atol=0)


def test_save_load_roundtrip(tmp_path, subhalo):
    path = subhalo.save(tmp_path / "m.npz")
    back = Mock.load(path)
    for name in ("data", "model", "arc_model", "point_source_model", "noise_map"):
        np.testing.assert_array_equal(getattr(back, name), getattr(subhalo, name))
    for name in ("log_flux_ratios", "observed_log_flux_ratios", "x_images", "p_tot", "beta"):
        np.testing.assert_array_equal(getattr(back.truth, name), getattr(subhalo.truth, name))
    for a, b in zip(back.truth.curved_arc, subhalo.truth.curved_arc, strict=True):
        np.testing.assert_array_equal(a, b)
    assert back.cutouts == subhalo.cutouts and back.truth.subhalo == subhalo.truth.subhalo
    assert back.truth.lens_params == subhalo.truth.lens_params
    assert back.frame == subhalo.frame and back.p_min == subhalo.p_min
    # the rebuilt true lens is the same lens
    x = np.linspace(-2, 2, 7)
    np.testing.assert_array_equal(np.asarray(back.lens.deflection(x, x)[0]),
                                  np.asarray(subhalo.lens.deflection(x, x)[0]))


def test_corrupt_files_raise(tmp_path, baseline):
    path = baseline.save(tmp_path / "m.npz")
    raw = path.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="not a readable"):
        Mock.load(tmp_path / "trunc.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match="not a readable"):
        Mock.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", a=np.ones(3))
    with pytest.raises(ValueError):
        Mock.load(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="no mock file"):
        Mock.load(tmp_path / "missing.npz")


def test_bad_arguments():
    with pytest.raises(ValueError, match="case"):
        make_mock("nope")
    with pytest.raises(ValueError, match="configuration"):
        make_mock("baseline", "ring")
    with pytest.raises(ValueError, match="p_min"):
        make_mock("baseline", None, -1.0)
    with pytest.raises(ValueError, match="snr_arc_range"):
        make_mock("baseline", None, 400.0, snr_arc_range=(200.0, 70.0))


def test_snr_arc_range_redraws_the_system(baseline):
    """A first draw outside snr_arc_range is rejected (lens, source, host drawn again from
    the same stream) until SNR_arc lands inside; an impossible range gives a clear error."""
    snr = baseline.snr_arc
    assert baseline.settings["draws"] == 1
    same = make_mock("baseline", "cross", 400.0, seed=3, snr_arc_range=(0.5 * snr, 2 * snr),
                     **SMALL)
    np.testing.assert_array_equal(same.data, baseline.data)
    lo, hi = 0.2 * snr, 0.9 * snr  # excludes the first draw
    other = make_mock("baseline", "cross", 400.0, seed=3, snr_arc_range=(lo, hi), **SMALL)
    assert other.settings["draws"] > 1 and lo <= other.snr_arc <= hi
    assert other.p_min == pytest.approx(400.0, rel=0.05)
    assert other.settings["snr_arc_range"] == [lo, hi]
    with pytest.raises(ValueError, match="no acceptable system in 2 source draws"):
        make_mock("baseline", "cross", 400.0, seed=3, snr_arc_range=(1e6, 2e6), max_draws=2,
                  **SMALL)


def test_suite_specs():
    specs = suite_specs("paper27", seed=2)
    assert len(specs) == 27 and len({s.seed for s in specs}) == 27
    assert all(dict(s.overrides) == {"snr_arc_range": (70.0, 200.0)} for s in specs)
    assert suite_specs("paper27", snr_arc_range=None)[0].overrides == ()
    assert {(s.case, s.configuration, s.p_min) for s in specs} == {
        (c, k, p) for c in ("baseline", "multipoles", "subhalo")
        for k in ("cross", "cusp", "fold") for p in (400.0, 700.0, 900.0)}
    hs = suite_specs("high_snr", n=5, case="multipoles_physical", cutout_size=50)
    assert len(hs) == 5 and all(s.source == "sersic" and s.p_min == 5e5 for s in hs)
    assert dict(hs[0].overrides) == {"cutout_size": 50}
    with pytest.raises(ValueError):
        suite_specs("paper27", n=3)


def _resave(path, out, **changes):
    with np.load(path, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    arrays.update(changes)
    np.savez_compressed(out, **arrays)
    return out


def test_load_refuses_wrong_shapes_and_non_finite_data(tmp_path, baseline):
    path = baseline.save(tmp_path / "m.npz")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # atomic save
    data = np.load(path)["data"]
    bad = _resave(path, tmp_path / "shape.npz", data=data[:-1])
    with pytest.raises(ValueError, match=r"data has shape \(89, 90\), the frame needs"):
        Mock.load(bad)
    bad = _resave(path, tmp_path / "nan.npz", data=np.full_like(data, np.nan))
    with pytest.raises(ValueError, match=f"data has {data.size} non-finite"):
        Mock.load(bad)
    bad = _resave(path, tmp_path / "truth.npz", **{"truth.x_images": np.zeros(5)})
    with pytest.raises(ValueError, match=r"truth x_images has shape \(5,\)"):
        Mock.load(bad)
    assert np.array_equal(Mock.load(path).data, baseline.data)


def test_bad_options_raise_before_any_work():
    with pytest.raises(ValueError, match="max_draws"):
        make_mock("baseline", None, 400.0, max_draws=0)
    with pytest.raises(ValueError, match="quasar_flux"):
        make_mock("baseline", None, 400.0, quasar_flux=-1.0)
