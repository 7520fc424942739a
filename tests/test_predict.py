"""The whole chain from an image (jaxcab.fit.predict): no truth read, resumable, bad input."""

import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import predict_flux_ratios
from jaxcab.observation import Observation

SMALL = dict(macromodels=("epl_shear",), n_realizations=2,
             macro_options=dict(n_starts=1, max_steps=150, n_candidates=8, polish=False),
             cab_options=dict(max_steps=300))


@pytest.fixture(scope="module")
def from_mock(mock, tmp_path_factory):
    lines = []
    out = tmp_path_factory.mktemp("chain")
    return predict_flux_ratios(mock, out=out, log=lines.append, **SMALL), out, lines


def test_the_chain_reads_no_truth(mock, from_mock):
    """Acceptance (issue 18): the entry point on the truth-stripped Observation of the mock
    gives the same numbers as on the mock itself (and on an Observation carrying the
    truth, which the chain drops)."""
    pred, _, lines = from_mock
    assert set(pred.log_flux_ratios()) == {"epl_shear", "cab"}
    assert pred.cab_from == "epl_shear" and pred.cab.sigma is not None
    assert np.all(np.isfinite(pred.log_flux_ratios()["cab"]))
    assert any("fit_cab: " in line and "converged" in line for line in lines)
    for obs in (Observation.from_mock(mock, keep_truth=False), Observation.from_mock(mock)):
        again = predict_flux_ratios(obs, **SMALL)
        for name, f in pred.log_flux_ratios().items():
            np.testing.assert_array_equal(again.log_flux_ratios()[name], f)
        np.testing.assert_array_equal(again.sigma()["cab"], pred.sigma()["cab"])


def test_the_chain_resumes_from_its_folder(mock, from_mock):
    pred, out, _ = from_mock
    assert sorted(p.name for p in out.iterdir()) == ["fit_cab.npz", "fit_epl_shear.npz"]
    lines = []
    again = predict_flux_ratios(mock, out=out, log=lines.append, **SMALL)
    assert all("loaded" in line for line in lines) and len(lines) == 2
    for name, f in pred.log_flux_ratios().items():
        np.testing.assert_array_equal(again.log_flux_ratios()[name], f)
    assert again.wall_s == pytest.approx(pred.wall_s)


def test_bad_input(mock):
    with pytest.raises(TypeError, match="Mock or an Observation"):
        predict_flux_ratios({"data": 1})
    with pytest.raises(ValueError, match="macromodels must be"):
        predict_flux_ratios(mock, macromodels=("sie",))
    with pytest.raises(ValueError, match="cab_from"):
        predict_flux_ratios(mock, macromodels=("epl_shear",), cab_from="epl_shear_multipoles")
    with pytest.raises(ValueError, match="n_realizations"):
        predict_flux_ratios(mock, n_realizations=-1)
