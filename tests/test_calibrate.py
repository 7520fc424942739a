"""calibrate_systematics and Calibration (issue 17): estimates from task records, the spec it
runs, and (slow) one end-to-end run on tiny mocks."""

import numpy as np
import pytest

from jaxcab.campaign.calibrate import (
    Calibration,
    calibrate_systematics,
    calibration_from_results,
    calibration_spec,
)
from jaxcab.campaign.spec import parse_spec
from jaxcab.stats import INCIDENCE, systematic_covariance


def _record(i, s, certified=True, converged=True):
    f_true = np.linspace(-1, 1, 6)
    return {"id": f"t{i}", "case": "baseline", "snr_arc": 1e4, "p_min_target": 5e5,
            "F_true": f_true.tolist(), "mu_true": [2.0, -3.0, 4.0, -5.0],
            "lambda_tan_true": [2.0, 3.0, 4.0, 5.0],
            "settings": {"cutout_size": 40, "pixel_scale": 0.05, "psf_sigma": 0.08},
            "fits": {"cab": {"F_pred": (f_true - s).tolist(), "converged": converged,
                             "certified": [certified], "deflector": "sie"}}}


def test_estimates_from_records_use_certified_fits_and_list_the_others():
    rng = np.random.default_rng(0)
    s = rng.normal(0, 0.03, (20, 4)) @ INCIDENCE.T
    recs = [_record(i, s[i], certified=i != 3) for i in range(20)]
    cal = calibration_from_results(recs)
    assert cal.n_used == 19 and cal.not_used == ("t3",)
    sig, c = systematic_covariance(np.delete(s, 3, axis=0))
    assert cal.sigma_s == pytest.approx(sig) and cal.c == pytest.approx(c)
    assert cal.pcc == pytest.approx(0.5) and cal.pcc_12 == pytest.approx(0.25)
    assert cal.paper == (0.030, 0.24)
    row = cal.summary(n_boot=50)
    assert row["n_certified"] == 19 and row["not_used"] == ["t3"]
    assert 0 < row["sigma_s_err"] < sig
    # records without the fitted |mu| or the Hessian leave NaN; with them, their values
    assert cal.mu_fit.shape == (20, 4) and np.all(np.isnan(cal.hess_min))
    recs[0]["fits"]["cab"].update(magnifications=[[1.0, 2.0, 3.0, 4.0]], hess_min=[0.25],
                                  hess_max=[2.0], loss=[1.0], grad_norm=[1e-3])
    cal = calibration_from_results(recs)
    assert cal.hess_min[0] == 0.25 and cal.mu_fit[0].tolist() == [1.0, 2.0, 3.0, 4.0]


def test_failed_fits_are_not_used():
    recs = [_record(0, np.zeros(6)), _record(1, np.ones(6) * 0.1)]
    recs[1]["fits"]["cab"]["F_pred"] = [None] * 6
    cal = calibration_from_results(recs)
    assert cal.n_used == 1 and cal.not_used == ("t1",) and cal.sigma_s == 0.0
    with pytest.raises(ValueError, match="no task record with a CAB fit"):
        calibration_from_results([{"fits": {}}])


def test_the_spec_it_runs():
    spec = parse_spec(calibration_spec("subhalo", 3, 2, cutout_size=50, cab="sis",
                                       images="noiseless", solver="dogleg", p_min=700.0))
    assert len(spec.tasks) == 3
    t = spec.tasks[0]
    assert t.fit["cab_deflector"] == "sis" and t.fit["certify"] is True
    assert t.fit["solver"] == "dogleg" and t.fit["cab_images"] == "noiseless"
    assert t.mock.case == "subhalo" and t.mock.p_min == 700.0
    with pytest.raises(ValueError, match="cab_deflector must be one of"):
        parse_spec(calibration_spec(cab="nfw"))
    with pytest.raises(ValueError, match="solver must be one of"):
        parse_spec(calibration_spec(solver="adam"))


def test_the_sersic_core_option_of_the_spec():
    bare = parse_spec(calibration_spec(n_mocks=1)).tasks[0]
    auto = parse_spec(calibration_spec(n_mocks=1, sersic_core="auto")).tasks[0]
    num = parse_spec(calibration_spec(n_mocks=1, sersic_core=0.003)).tasks[0]
    assert bare.fit["cab_sersic_core"] == 0.0
    # the default stays out of the task id: the committed row's first mock keeps its id
    row = parse_spec(calibration_spec(n_mocks=1, polish="none")).tasks[0]
    assert row.id.endswith("-seed0-9b2919f127")
    assert auto.fit["cab_sersic_core"] == "auto" and num.fit["cab_sersic_core"] == 0.003
    assert len({bare.id, auto.id, num.id}) == 3 and "coreauto" in auto.group
    for bad in ("big", -0.01, True):
        text = calibration_spec(n_mocks=1).replace(
            'cab_images = "noisy"', f"cab_images = \"noisy\"\ncab_sersic_core = "
            f"{bad if not isinstance(bad, str) else repr(bad)}".replace("True", "true")
            .replace("'", '"'))
        with pytest.raises(ValueError, match="cab_sersic_core must be"):
            parse_spec(text)


def test_plot(tmp_path):
    cal = calibration_from_results([_record(i, np.full(6, 0.01 * i)) for i in range(3)])
    cal.plot_vs_magnification(tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 1000
    assert isinstance(cal, Calibration)


@pytest.mark.slow
def test_calibrate_systematics_end_to_end(tmp_path):
    """Two tiny mocks through the campaign machinery; a rerun resumes (no new fits)."""
    kw = dict(n_mocks=2, p_min=5e3, cutout_size=16, pixel_scale=0.1, psf_sigma=0.16,
              max_steps=100, out=tmp_path / "cal", progress=False)
    cal = calibrate_systematics(**kw)
    assert len(cal.ids) == 2 and cal.errors.shape == (2, 6)
    assert np.all(np.isfinite(cal.errors[cal.used]))
    assert (tmp_path / "cal" / "calibration.json").exists()
    again = calibrate_systematics(**kw)
    np.testing.assert_array_equal(again.errors, cal.errors)
