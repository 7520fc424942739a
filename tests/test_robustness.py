"""Tests of the CAB robustness check: jaxcab.fit.checks.robustness (variants of one fit, the robust
covariance), jaxcab.campaign.robustness (stores combined mock by mock) and the source order
option (fit_cab / fit_macromodel n_max, campaign cab_n_max / cab_cutout_size)."""

import json

import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.campaign.robustness import combine, mock_key, write_robustness_report
from jaxcab.campaign.spec import parse_spec
from jaxcab.fit import CABModel, MacroModel, cab_robustness_check, fit_cab, robust_covariance


def test_robust_covariance_adds_each_shift_as_a_direction():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 6))
    cov0 = a @ a.T * 1e-3
    f0 = rng.normal(size=6)
    np.testing.assert_allclose(robust_covariance(f0, cov0, f0[None]), cov0)  # no shift
    d1, d2 = rng.normal(0, 0.1, 6), rng.normal(0, 0.1, 6)
    cov = robust_covariance(f0, cov0, np.stack([f0 + d1, f0 + d2]))
    np.testing.assert_allclose(cov, cov0 + np.outer(d1, d1) + np.outer(d2, d2))
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    # the variance along a shift grows by its square
    u = d1 / np.linalg.norm(d1)
    assert u @ robust_covariance(f0, cov0, f0 + d1) @ u == pytest.approx(
        u @ cov0 @ u + d1 @ d1)
    with pytest.raises(ValueError, match="f_variants"):
        robust_covariance(f0, cov0, np.zeros((2, 5)))
    with pytest.raises(ValueError, match="cov0"):
        robust_covariance(f0, cov0[:5], f0)


def _record(seed, f_pred, sigma, *, f_true=None, fit_hash="abc", converged=True):
    cov = np.diag(np.asarray(sigma, float) ** 2)
    f_true = np.zeros(6) if f_true is None else f_true
    return {"id": f"g-multipoles-cusp-pmin400-seed{seed}-{fit_hash}", "group": "g",
            "case": "multipoles", "configuration": "cusp", "p_min": 400.0, "snr_arc": 100.0,
            "t": 1.0, "a4": 0.015, "F_true": list(f_true), "F_obs": list(f_true),
            "settings": dict(cutout_size=40, pixel_scale=0.05),
            "fits": {"cab": {"F_pred": list(f_pred), "cov": cov.tolist(),
                             "sigma": list(sigma), "converged": converged,
                             "sigma_kind": "empirical+sys"}}}


def test_combine_matches_mocks_and_inflates_only_where_variants_move():
    s = np.full(6, 0.04)
    still = np.full(6, 0.01)
    moved = np.array([0.2, 0, 0, 0, 0, 0])  # 5 sigma off the truth on F01 ...
    base = [_record(1, still, s), _record(2, moved, s)]
    var = [_record(1, still, s, fit_hash="v1"), _record(2, np.zeros(6), s, fit_hash="v1")]
    assert mock_key(base[0]) == mock_key(var[0]) == "g-multipoles-cusp-pmin400-seed1"
    robust, rows = combine(base, {"v": var, "empty": []})
    assert len(robust) == 2 and len(rows) == 4
    np.testing.assert_allclose(robust[0]["fits"]["cab"]["cov"], np.diag(s**2))
    cov2 = np.asarray(robust[1]["fits"]["cab"]["cov"])
    assert cov2[0, 0] == pytest.approx(0.04**2 + 0.2**2) and cov2[1, 1] == pytest.approx(0.04**2)
    assert robust[1]["fits"]["cab"]["sigma_kind"] == "empirical+sys+variants"
    assert base[1]["fits"]["cab"]["cov"][0][0] == pytest.approx(0.04**2)  # base untouched
    r2 = {(r["mock"].rsplit("seed", 1)[1], r["variant"]): r for r in rows}
    row = r2["2", "v"]
    assert row["max_shift_F"] == pytest.approx(0.2)
    assert row["max_shift_sigma"] == pytest.approx(0.2 / np.hypot(0.04, 0.04))
    assert row["base_max_abs_delta"] == pytest.approx(0.2 / np.hypot(0.04, 0.02))
    # ... and within 1 sigma once the shift is in the covariance
    assert row["robust_max_abs_delta"] == pytest.approx(
        0.2 / np.sqrt(0.04**2 + 0.2**2 + 0.02**2))
    assert np.isnan(r2["2", "empty"]["max_shift_sigma"])  # the variant lacks the mock
    # a base without a usable CAB fit is left out
    robust, rows = combine([_record(3, still, s, converged=False)], {"v": var})
    assert robust == [] and rows == []


def test_robustness_report_from_two_stores(tmp_path):
    from jaxcab.campaign.store import Store

    spec = parse_spec('name = "b"\n[fit]\nmethods = ["cab"]\n[[group]]\nlabel = "g"\n'
                      'suite = "paper27"\ncases = ["multipoles"]\n')
    s = np.full(6, 0.04)
    dirs = []
    for name, shift in (("b", 0.2), ("v", 0.0)):
        store = Store.create(tmp_path / name, spec)
        for task in spec.tasks[:2]:
            rec = _record(task.mock.seed, np.full(6, shift), s)
            rec["id"] = task.id
            store.write_result(task.id, rec)
        dirs.append(tmp_path / name)
    path = write_robustness_report(dirs[0], dirs[1:], tmp_path / "rob")
    text = path.read_text()
    assert "base + variant shifts" in text and (tmp_path / "rob" / "shifts.csv").is_file()
    # the shift 0.2 / hypot(0.04, 0.04) = 3.5 combined sigma flags both mocks
    assert "more than 3 combined sigma (the check's flag): 2:" in text
    fp = (tmp_path / "rob" / "false_positives.csv").read_text().splitlines()
    assert len(fp) == 3  # header, base, robust
    base_row, robust_row = (dict(zip(fp[0].split(","), r.split(","), strict=True))
                            for r in fp[1:])
    assert int(base_row["mocks_3sigma"]) == 2 and int(robust_row["mocks_3sigma"]) == 0
    Store.create(tmp_path / "empty", spec)
    with pytest.raises(ValueError, match="no finished CAB fit"):
        write_robustness_report(tmp_path / "empty", dirs[1:], tmp_path / "rob2")


def test_robustness_check_rejects_bad_variants(mock):
    with pytest.raises(ValueError, match="at least two variants"):
        cab_robustness_check(mock, {"base": {}})
    with pytest.raises(ValueError, match="mapping"):
        cab_robustness_check(mock, {"base": {}, "bad": 3})


@pytest.mark.slow
def test_source_order_is_validated_and_reaches_the_fit(mock):
    with pytest.raises(ValueError, match="n_max"):
        MacroModel(n_max=-1)
    with pytest.raises(ValueError, match="n_max"):
        CABModel.from_signs([1.0] * 4, [1.0] * 4, [1.0] * 4, n_max=2.5)
    with pytest.raises(ValueError, match="n_max"):
        fit_cab(mock, images=np.asarray(mock.model)[None], n_max=-2, max_steps=1)
    with pytest.raises(ValueError, match="n_max"):
        jaxcab.fit_macromodel(mock, n_max=True, init="truth", n_starts=1, max_steps=1)
    macro = jaxcab.fit_macromodel(mock, init="truth", n_starts=1, max_steps=2, polish=False,
                                  n_max=3)
    assert macro.model.n_max == 3
    # a CAB started from it keeps its order unless told otherwise
    cab = fit_cab(mock, images=np.asarray(mock.model)[None], init=macro, max_steps=2)
    assert cab.model.n_max == 3
    assert fit_cab(mock, images=np.asarray(mock.model)[None], init=macro, max_steps=2,
                   n_max=4).model.n_max == 4


@pytest.mark.parametrize(("line", "match"), [
    ("cab_n_max = -1", "cab_n_max must be an integer >= 0"),
    ("cab_n_max = 5.5", "cab_n_max must be an integer"),
    ("cab_cutout_size = 4", "cab_cutout_size must be 0"),
    ("cab_cutout_size = true", "cab_cutout_size must be an integer"),
])
def test_campaign_source_and_cutout_options_are_checked(line, match):
    text = ('name = "x"\n[fit]\nmethods = ["cab"]\n' + line
            + '\n[[group]]\nlabel = "g"\nsuite = "paper27"\ncases = ["multipoles"]\n')
    with pytest.raises(ValueError, match=match):
        parse_spec(text)


def test_campaign_options_change_ids_only_off_their_defaults():
    body = '\n[[group]]\nlabel = "g"\nsuite = "paper27"\ncases = ["multipoles"]\n'
    ids = {}
    for extra in ("", "cab_n_max = 5\ncab_cutout_size = 0", "cab_n_max = 12",
                  "cab_cutout_size = 24"):
        spec = parse_spec('name = "x"\n[fit]\nmethods = ["cab"]\n' + extra + body)
        ids[extra] = [t.id for t in spec.tasks]
        assert spec.tasks[0].fit["cab_n_max"] == (12 if "12" in extra else 5)
    assert ids[""] == ids["cab_n_max = 5\ncab_cutout_size = 0"]
    assert len({tuple(v) for v in ids.values()}) == 3
    json.dumps(ids)  # plain strings


@pytest.mark.slow
def test_robustness_check_refits_each_variant(mock):
    lines = []
    check = cab_robustness_check(mock, {"base": {}, "12 px": {"cutout_size": 12},
                                        "n_max 7": {"n_max": 7}},
                                 n_realizations=3, max_steps=300, log=lines.append)
    assert check.labels == ("base", "12 px", "n_max 7") and len(lines) == 3
    assert [r.model.n_max for r in check.results] == [5, 5, 7]
    assert check.results[1].per_realization.shape == (3, 6)
    assert all(r.n_converged >= 2 for r in check.results)
    f = check.log_flux_ratios
    base_cov = check.results[0].empirical_covariance()
    np.testing.assert_allclose(check.covariance, robust_covariance(f[0], base_cov, f[1:]))
    assert np.all(check.sigma_robust >= check.sigma[0] - 1e-12)
    np.testing.assert_allclose(check.shift[0, 2], np.abs(f[0] - f[2]) / np.sqrt(
        check.sigma[0] ** 2 + check.sigma[2] ** 2))
    assert check.max_shift == pytest.approx(np.nanmax(check.shift))
    # the small, well-constrained Sérsic mock is robust to both choices (vs the base; the
    # two variants' sigma, from 3 realisations, are too rough to compare them with each other)
    assert np.max(check.shift[0]) < 3.0, check.shift[0]
    err = np.abs(f - np.asarray(mock.truth.log_flux_ratios))
    assert np.all(err[0] < 0.15) and np.all(err < 3 * np.hypot(check.sigma, 0.02)), err


def test_campaign_worker_applies_the_cab_source_order_and_cutout_size(mock):
    from jaxcab.campaign.spec import FIT_DEFAULTS
    from jaxcab.campaign.worker import _cab

    fit = {**FIT_DEFAULTS, "n_realizations": 2, "max_steps": 5, "cab_n_max": 4,
           "cab_cutout_size": 12}
    rec = _cab(mock, "truth", "truth", 0, fit)
    assert rec["n_max"] == 4 and rec["cutout_sides"] == [[12, 12]] * 4
    assert rec["n_pixels"] == 4 * 144 and len(rec["per_realization"]) == 2
    assert [max(c.ny, c.nx) for c in mock.cutouts] == [16] * 4  # the mock is untouched


def test_source_order_bic_counts_parameters_and_pixels(mock):
    from jaxcab.fit import source_order_bic

    with pytest.raises(ValueError, match="two distinct"):
        source_order_bic(mock, (5, 5))
    with pytest.raises(ValueError, match="two distinct"):
        source_order_bic(mock, (5, -1))
    lines = []
    b = source_order_bic(mock, (2, 4), max_steps=300, log=lines.append)
    assert b.orders == (2, 4) and len(lines) == 2 and b.n_pixels == 4 * 16 * 16
    assert b.n_params[1] - b.n_params[0] == 15 - 6  # (n + 1)(n + 2) / 2 shapelet amplitudes
    np.testing.assert_allclose(b.bic, b.chi2 + b.n_params * np.log(b.n_pixels))
    assert b.best == b.orders[int(np.argmin(b.bic))] and b.converged.all()
    # chi² of the fitted data set: twice the fit's loss, less its (tiny) prior term
    for r, c2 in zip(b.results, b.chi2, strict=True):
        loss = float(np.min(r.losses))
        assert 0.0 <= 2 * loss - c2 < 1e-2 * c2, (loss, c2)
    assert 0.8 < b.chi2[0] / b.n_pixels < 1.2  # a fit to the noise level
