"""The referee's lenstronomy CAB likelihood (``benchmarks/_lenstronomy_cab.py``, used by
``examples/sys_uncert_referee.py``) is jaxcab's CAB likelihood: on a tiny mock (four 16 x 16
cutouts, supersampling 1 and 2) the two log-likelihoods agree at the truth's CAB start and at a
perturbed point, and the parameter maps round-trip.

Tolerance: the one modelled difference is the point sources (lenstronomy interpolates a PSF
supersampled 11 times, jaxcab integrates it exactly): measured 0.018 in log L of -563 here
(1024 pixels) and 0.14 in -1.6e6 on the high-SNR mocks (6400 pixels); asserted
0.05 + 1e-6 |log L|.
"""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit._init import cab_init
from jaxcab.fit._inputs import fit_inputs
from jaxcab.likelihood import log_likelihood
from jaxcab.mocks import make_mock

pytest.importorskip("lenstronomy")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from _lenstronomy_cab import LenstronomyCAB  # noqa: E402


@pytest.mark.slow
@pytest.mark.parametrize("s", [1, 2])
def test_lenstronomy_cab_likelihood_is_jaxcabs(s):
    mock = make_mock("baseline", "cross", 1e4, seed=3, theta_E=1.5, n_pix=90, cutout_size=16,
                     supersampling=s, source="sersic", source_size_scale=0.3)
    images = np.asarray(mock.noise_realizations(1, jax.random.PRNGKey(0)))
    inp = fit_inputs(mock, images=images[0])
    setup, p0 = cab_init(mock, "truth")
    lt = LenstronomyCAB(mock, inp.problem, np.asarray(inp.data.data), setup, p0)

    def logl_jax(params):
        params = {k: jnp.asarray(v) for k, v in params.items()}
        return float(log_likelihood(inp.problem, inp.data, *setup.build(params)).log_likelihood)

    back = lt.params_from_v(lt.v0)
    for k, v in p0.items():
        np.testing.assert_allclose(back[k], np.asarray(v), atol=1e-12, err_msg=k)
    np.testing.assert_allclose(lt.log_flux_ratios(lt.v0), setup.log_flux_ratios(p0),
                               atol=1e-12)
    rng = np.random.default_rng(1)
    v1 = lt.v0 * (1.0 + 1e-3 * rng.standard_normal(lt.v0.size))
    for v in (lt.v0, v1):
        ref = logl_jax(lt.params_from_v(v))
        got = lt.log_likelihood(v)
        assert abs(got - ref) < 0.05 + 1e-6 * abs(ref), (got, ref)
    # the old timing set-up (no PSF margin, b_n as is) is a different likelihood
    raw = LenstronomyCAB(mock, inp.problem, np.asarray(inp.data.data), setup, p0,
                         faithful=False)
    assert abs(raw.log_likelihood(raw.v0) - logl_jax(p0)) > 0.5
