"""Tests of the fit panels (jaxcab.plots.fit), the flux-ratio corner (jaxcab.plots.corner), fit
storage (jaxcab.fit.storage) and the flux-ratio table (jaxcab.report), without optimising:
results are built at the truth so that the expected values are exact."""

import dataclasses
import json

import jax.numpy as jnp
import matplotlib
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import CABResult, FitResult, MacroModel, cab_init, macro_params, source_params
from jaxcab.fit.global_search import PointSourceCandidates, SearchInfo
from jaxcab.fit.sample import Posterior
from jaxcab.fit.storage import load_result, save_result
from jaxcab.plots.corner import FluxRatioSet, plot_flux_ratio_corner
from jaxcab.plots.fit import FitView, fit_view, plot_fit
from jaxcab.report import format_rows, load_fit, save_fit, table_rows
from jaxcab.stats import log_flux_ratios
from jaxcab.vocabulary import JaxcabDeprecationWarning

matplotlib.use("Agg")


def _fake_posterior(fr, d=3):
    n = fr.shape[0]
    z = np.zeros(n)
    return Posterior({"theta_E": np.linspace(1.4, 1.6, n)}, np.ones((n, d)), np.ones((n, 4)),
                     fr, z, 0.8, 0, z.astype(bool), z.astype(int), 0.1, np.ones(6), np.ones(6),
                     np.ones(d), np.ones(d), 1.0, 2.0)


@pytest.fixture(scope="module")
def macro_truth(mock):
    """A FitResult at the true lens and source (what a perfect fit would return)."""
    t = mock.truth
    s = t.source
    src = source_params(s.R_sersic, s.n_sersic, s.q, s.phi, s.center_x, s.center_y,
                        0.5 * s.R_sersic)
    p = macro_params(t.lens_params, src, t.x_images, t.y_images, multipoles=False)
    mu = np.abs(np.asarray(t.point_magnification))
    rng = np.random.default_rng(0)
    fr = np.asarray(log_flux_ratios(mu)) + 0.01 * rng.normal(size=(200, 6))
    sigma = 0.5 * np.subtract(*np.percentile(fr, [75, 25], axis=0))
    return FitResult(MacroModel(), {k: np.asarray(v) for k, v in p.items()}, {"q": 0.8},
                     mu, np.asarray(log_flux_ratios(mu)), 12.5, True, np.array([12.5]),
                     np.array([True]), np.array([7]), 13.0, 1.0, 2.0,
                     covariance=np.cov(fr, rowvar=False), sigma=sigma,
                     sigma_std=fr.std(0), posterior=_fake_posterior(fr), search=_search())


def _search():
    """A search record as fit_macromodel writes it (nested dataclasses, mixed dict)."""
    a = np.arange(3.0)
    cands = PointSourceCandidates(*([a] * 11))
    return {"info": SearchInfo(cands, np.array([0, 2]), a[:2], np.array([2])),
            "best_stage": "polish", "polish_losses": a, "n": 3}


@pytest.fixture(scope="module")
def cab_truth(mock):
    """A CABResult of two identical 'realisations' at the true CAB quantities."""
    setup, p = cab_init(mock, "truth")
    params = {k: np.stack([np.asarray(v)] * 2) for k, v in p.items()}
    per = np.asarray(log_flux_ratios(np.abs(params["lambda_rad"] * params["lambda_tan"])))
    cov = np.diag(np.full(6, 0.03**2))
    return CABResult(setup, {k: np.asarray(v) for k, v in p.items()}, params, per, per[0],
                     np.array([True, False]), np.zeros((2, 1)), np.ones((2, 1), int),
                     np.zeros(2, int), 1.0, 3.0, 4.0, (np.eye(3), 2 * np.eye(3)),
                     covariance=cov, sigma=np.sqrt(np.diag(cov)), sigma_stat=0.5 * cov,
                     sigma_sys=0.5 * cov, stat_kind="mcmc", sigma_s=0.03, c=0.01,
                     posterior=_fake_posterior(np.tile(per[0], (20, 1))),
                     sampled_realization=0)


def _assert_same(a, b, name=""):
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), name
        for f in dataclasses.fields(a):
            _assert_same(getattr(a, f.name), getattr(b, f.name), f"{name}.{f.name}")
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), name
        for k in a:
            _assert_same(a[k], b[k], f"{name}.{k}")
    elif isinstance(a, tuple) and a and hasattr(a[0], "shape"):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{name}.{i}")
    elif hasattr(a, "shape"):
        assert np.asarray(a).dtype == np.asarray(b).dtype, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    else:
        assert a == b and type(a) is type(b), (name, a, b)


@pytest.mark.parametrize("which", ["epl_shear", "cab"])
def test_storage_round_trip_is_exact(tmp_path, macro_truth, cab_truth, which):
    result = macro_truth if which == "epl_shear" else cab_truth
    path = save_result(tmp_path / "r.npz", result, extra={"img": np.arange(6.0)},
                       info={"method": which, "n": 3})
    back, extra, info = load_result(path)
    _assert_same(result, back)
    assert back.model == result.model  # static configuration (signs, n_max) restored
    np.testing.assert_array_equal(extra["img"], np.arange(6.0))
    assert info == {"method": which, "n": 3}


def test_storage_rejects_bad_input(tmp_path, macro_truth):
    with pytest.raises(ValueError, match="FitResult or CABResult"):
        save_result(tmp_path / "x.npz", {"a": 1})
    with pytest.raises(ValueError, match="JSON"):
        save_result(tmp_path / "x.npz", macro_truth, info={"f": object()})
    with pytest.raises(ValueError, match="no fit result"):
        load_result(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable"):
        load_result(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", metadata=np.array('{"format": "x"}'))
    with pytest.raises(ValueError, match="format"):
        load_result(tmp_path / "other.npz")
    # only jaxcab classes are rebuilt from a file
    path = save_result(tmp_path / "ok.npz", macro_truth)
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays.pop("metadata")))
    meta["layout"]["type"] = "subprocess:Popen"
    np.savez(tmp_path / "evil.npz", metadata=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ValueError, match="not a jaxcab class"):
        load_result(tmp_path / "evil.npz")


def test_macro_view_at_truth_is_exact(mock, macro_truth):
    view = fit_view(mock, macro_truth, image=mock.model)
    # the true lens and source on the noiseless image: the model is the data
    assert view.chi2 < 1e-10 * view.n_pixels
    assert np.max(np.abs(view.residual)) < 1e-4
    assert not np.any(view.residual[~view.mask])
    np.testing.assert_allclose(view.log_mu_fit, view.log_mu_true, rtol=0, atol=1e-10)
    np.testing.assert_allclose(view.cab_fit, view.cab_true, rtol=1e-9, atol=1e-12)
    # the noisy data: normalised residuals of unit scatter
    noisy = fit_view(mock, macro_truth)
    assert abs(np.std(noisy.residual[noisy.mask]) - 1.0) < 0.1
    # extents: one pixel per pixel, the cutout's own position
    c = mock.cutouts[0]
    ext = view.extents[0]
    h, w = view.mask.shape[1:]
    assert np.isclose(ext[1] - ext[0], w * mock.frame.pixel_scale)
    assert ext[0] < view.x_true[0] < ext[1] and ext[2] < view.y_true[0] < ext[3]
    assert np.isclose(ext[0] + 0.5 * mock.frame.pixel_scale, float(mock.frame.x[c.col0]))


def test_cab_view_uses_each_cutouts_lens(mock, cab_truth):
    view = fit_view(mock, cab_truth, image=mock.model, realization=1)
    assert view.realization == 1 and view.method == "CAB"
    # at theta0 the CAB quantities of the truth (CAB init), and the CAB lens of cutout k
    # has the true magnification at its image
    np.testing.assert_allclose(view.cab_fit, view.cab_true, rtol=1e-9, atol=1e-12)
    for k, c in enumerate(mock.cutouts):
        i = int(round(float((mock.truth.y_images[k] - mock.frame.y[c.row0])
                            / mock.frame.pixel_scale)))
        j = int(round(float((mock.truth.x_images[k] - mock.frame.x[c.col0])
                            / mock.frame.pixel_scale)))
        # within a pixel of the image the CAB and true maps agree to ~10% (smooth lens)
        assert abs(view.log_mu_fit[k, i, j] - view.log_mu_true[k, i, j]) < 0.05
    assert view.chi2 / view.n_pixels < 1.0  # the CAB at the truth is close to the model
    with pytest.raises(ValueError, match="realization"):
        fit_view(mock, cab_truth, realization=2)
    with pytest.raises(ValueError, match="frame image"):
        fit_view(mock, cab_truth, image=np.zeros((3, 3)))


def test_view_round_trip_and_plots(tmp_path, mock, macro_truth, cab_truth):
    view = fit_view(mock, cab_truth)
    assert view.realization == 0  # the sampled one
    save_fit(tmp_path, "cab", cab_truth, view, {"method": "cab"})
    res, back, info = load_fit(tmp_path / "fit_cab.npz")
    assert info["method"] == "cab" and isinstance(back, FitView)
    for k in ("residual", "log_mu_fit", "cab_fit", "extents"):
        np.testing.assert_array_equal(getattr(back, k), getattr(view, k))
    assert back.meta() == view.meta()
    fig = plot_fit(back, title="test")
    assert len(fig.axes) >= 20
    fig.savefig(tmp_path / "fit.png")
    sets = [FluxRatioSet("CAB", "r", mean=res.log_flux_ratios, covariance=res.covariance,
                         points=res.per_realization),
            FluxRatioSet("EPL + shear", "k", samples=macro_truth.posterior.log_flux_ratios),
            FluxRatioSet("best fit", "b", points=macro_truth.log_flux_ratios[None])]
    fig = plot_flux_ratio_corner(sets, mock.truth.log_flux_ratios,
                                 observed=mock.truth.observed_log_flux_ratios, pairs=(0, 1, 5))
    assert sum(ax.get_visible() for ax in fig.axes) == 6
    fig.savefig(tmp_path / "corner.png")
    assert (tmp_path / "fit.png").stat().st_size > 10_000


def test_corner_rejects_bad_sets():
    with pytest.raises(ValueError, match="samples"):
        FluxRatioSet("x", "r")
    with pytest.raises(ValueError, match="points"):
        FluxRatioSet("x", "r", points=np.zeros(6))
    with pytest.raises(ValueError, match="together"):
        FluxRatioSet("x", "r", mean=np.zeros(6))
    with pytest.raises(ValueError, match=r"\(n, 6\)"):
        FluxRatioSet("x", "r", samples=np.zeros((5, 4)))
    with pytest.raises(ValueError, match="pairs"):
        plot_flux_ratio_corner([FluxRatioSet("x", "r", samples=np.zeros((5, 6)))],
                               np.zeros(6), pairs=(0, 7))


def test_table_rows_follow_the_paper_definitions(mock, macro_truth, cab_truth):
    # an "observed" anomaly of 0.2 in image 1 (as a subhalo would cause)
    t = mock.truth
    obs = t.log_flux_ratios + 0.2 * np.array([-1.0, 0.0, 0.0, 1.0, 1.0, 0.0])
    t = dataclasses.replace(t, observed_log_flux_ratios=obs)
    mock = dataclasses.replace(mock, truth=t)
    rows = table_rows(mock, "cab", cab_truth)
    assert [r.pair for r in rows] == ["F01", "F02", "F03", "F12", "F13", "F23"]
    for k, r in enumerate(rows):
        assert r.f_true == pytest.approx(t.log_flux_ratios[k])
        assert r.f_obs == pytest.approx(t.observed_log_flux_ratios[k])
        s = np.sqrt(0.03**2 + 0.02**2)
        assert r.sigma == pytest.approx(0.03)
        assert r.delta_f == pytest.approx((r.f_pred - r.f_true) / s)
        assert r.delta_f_obs == pytest.approx((r.f_pred - r.f_obs) / s)
        assert (r.flag != "") == (abs(r.delta_f_obs) > 3)
    # CAB at the truth: the pairs with image 1 are flagged (0.2 / 0.036 > 5), the others not
    assert [r.flag for r in rows] == ["ANOMALY >5", "", "", "ANOMALY >5", "ANOMALY >5", ""]
    # the macromodel's sigma is its 50% half-width
    m_rows = table_rows(mock, "epl_shear", macro_truth)
    np.testing.assert_allclose([r.sigma for r in m_rows], macro_truth.sigma)
    # no sigma: shown as n/a, deltaF with sigma_meas only
    bare = dataclasses.replace(macro_truth, sigma=None, covariance=None, posterior=None)
    b_rows = table_rows(mock, "epl_shear", bare)
    assert b_rows[0].sigma is None
    assert b_rows[0].delta_f == pytest.approx(b_rows[0].d_f / 0.02)
    text = format_rows(b_rows)
    assert "n/a" in text[2] and "EPL + shear" in text[2]
    with pytest.warns(JaxcabDeprecationWarning, match="'macro'"):
        assert table_rows(mock, "macro", bare) == b_rows


def test_cab_init_signs_survive_storage(tmp_path, cab_truth):
    save_result(tmp_path / "c.npz", cab_truth)
    back = load_result(tmp_path / "c.npz")[0]
    lenses = back.model.lens({k: jnp.asarray(v[0]) for k, v in back.params.items()})
    assert lenses.n == 4
    np.testing.assert_array_equal(back.model.sign_lambda_tan, cab_truth.model.sign_lambda_tan)
