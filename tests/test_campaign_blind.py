"""A campaign task as a user would run it (``blind = true``): the fits see an Observation of
the mock without its truth, the CAB's data sets are resampled from the macromodel fit's
residuals, and the numbers equal those of the same task with the truth at hand."""

import numpy as np
import pytest

from jaxcab.campaign import parse_spec
from jaxcab.campaign.worker import fit_source, run_task

SPEC = """
name = "blind"
[mock]
theta_E = 1.5
n_pix = 80
cutout_size = 14
supersampling = 1
source_size_scale = 0.3
[fit]
methods = ["epl_shear", "cab"]
n_realizations = 2
max_steps = 150
macro_starts = 2
macro_init = "generic"
cab_init = "epl_shear"
cab_images = "residuals"
sample = "laplace"
blind = {blind}
[[group]]
label = "a"
suite = "high_snr"
n = 1
p_min = 2000
case = "baseline"
"""


@pytest.mark.parametrize("edit, match", [
    (('macro_init = "generic"', 'macro_init = "truth"'), 'fit.macro_init = .truth. reads it'),
    (('cab_init = "epl_shear"', 'cab_init = "truth"'), "fit.cab_init"),
    (('cab_images = "residuals"', 'cab_images = "noisy"'), "fit.cab_images = .noisy. reads"),
    (("blind = true", "blind = true\ncab_cutout_size = 12"), "fit.cab_cutout_size"),
    (("blind = true", 'blind = "yes"'), "fit.blind must be true or false"),
])
def test_blind_specs_refuse_options_that_read_the_truth(edit, match):
    with pytest.raises(ValueError, match=match):
        parse_spec(SPEC.format(blind="true").replace(*edit))


def test_residual_images_need_a_macromodel_start():
    text = SPEC.format(blind="false").replace('cab_init = "epl_shear"', 'cab_init = "truth"')
    with pytest.raises(ValueError, match="residuals of the CAB's start fit"):
        parse_spec(text)


@pytest.mark.slow
def test_blind_task_gives_the_numbers_of_the_task_with_the_truth():
    blind = parse_spec(SPEC.format(blind="true")).tasks[0]
    seen = parse_spec(SPEC.format(blind="false")).tasks[0]
    assert blind.id != seen.id and blind.mock == seen.mock
    mock = blind.mock.build()
    assert not fit_source(mock, blind.fit).has_truth
    assert fit_source(mock, seen.fit).has_truth
    a, b = run_task(blind.to_dict()), run_task(seen.to_dict())
    for method in ("epl_shear", "cab"):
        fa, fb = a["fits"][method], b["fits"][method]
        np.testing.assert_array_equal(fa["F_pred"], fb["F_pred"])
        np.testing.assert_array_equal(fa["cov"], fb["cov"])
        assert fa["sigma_kind"] == fb["sigma_kind"]
    np.testing.assert_array_equal(a["fits"]["cab"]["per_realization"],
                                  b["fits"]["cab"]["per_realization"])
    assert a["fits"]["cab"]["sigma_kind"].endswith("+sys")
    # the truth enters the record after the fits, for the comparison only
    np.testing.assert_array_equal(a["F_true"], np.asarray(mock.truth.log_flux_ratios))
    assert a["fits"]["epl_shear"]["converged"]
    assert np.max(np.abs(np.subtract(a["fits"]["epl_shear"]["F_pred"], a["F_true"]))) < 0.2
