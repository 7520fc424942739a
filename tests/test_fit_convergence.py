"""A fit is "converged" only if it means something: blank or constant data are refused before
fitting; the whitened gradient norm at the end is recorded and bounds ``converged``."""

import jax
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import fit_cab, fit_macromodel
from jaxcab.fit._inputs import fit_inputs
from jaxcab.fit.optimise import BFGSOptions
from jaxcab.observation import Observation


@pytest.mark.parametrize("value", [0.0, 3.5])
def test_blank_or_constant_images_are_refused_before_fitting(mock, value):
    flat = np.full(mock.data.shape, value)
    with pytest.raises(ValueError, match="blank or constant"):
        fit_cab(mock, images=flat)
    with pytest.raises(ValueError, match=r"data set\(s\) \[1\]"):
        fit_cab(mock, images=np.stack([mock.data, flat]))
    with pytest.raises(ValueError, match="blank or constant"):
        fit_macromodel(Observation.from_mock(mock, data=flat))


def test_the_door_takes_mocks_and_observations_only(mock):
    with pytest.raises(TypeError, match="Mock or an Observation"):
        fit_inputs(np.zeros((90, 90)))
    inp = fit_inputs(mock)
    assert inp.data.data.shape == inp.problem.shape and not inp.data.batched
    np.testing.assert_array_equal(inp.x_images, mock.truth.x_images)
    batch = fit_inputs(mock, images=np.asarray(mock.noise_realizations(2, jax.random.key(1))))
    assert batch.data.batched and batch.data.data.shape[0] == 2


def test_frame_noise_map_is_stacked_and_broadcast_over_a_batch(mock):
    """make_data takes a frame-shaped rms map (inf off the cutouts) for a batch of frames:
    the same data as the map stacked by hand."""
    from jaxcab.likelihood.problem import make_data, problem_for

    problem = problem_for(mock)
    rms = np.full(mock.data.shape, np.inf)
    for c in mock.cutouts:
        rms[c.row0:c.row0 + c.ny, c.col0:c.col0 + c.nx] = 0.05
    images = np.stack([mock.data, mock.model])
    data = make_data(problem, images, mock.noise, noise_map=rms)
    want = np.where(np.asarray(problem.mask), 0.05**2, 1.0)
    assert data.fixed_variance.shape == (2, *problem.shape)
    np.testing.assert_array_equal(data.fixed_variance[1], want)
    rms[mock.cutouts[0].row0, mock.cutouts[0].col0] = np.inf
    with pytest.raises(ValueError, match="finite on every cutout pixel"):
        make_data(problem, images, mock.noise, noise_map=rms)


def test_solver_options_are_checked():
    for bad in (dict(max_steps=0), dict(batch_size=-1), dict(batch_size=1.5),
                dict(restarts=-1), dict(gtol=-1.0), dict(atol="1e-5")):
        with pytest.raises(ValueError):
            BFGSOptions(**bad)


@pytest.mark.slow
def test_gtol_zero_marks_every_fit_not_converged_and_restarts_them(mock):
    r = fit_cab(mock, 2, "truth", 0, max_steps=40, gtol=0.0)
    assert not r.converged.any() and np.all(r.grad_norm > 0)
    loose = fit_cab(mock, 2, "truth", 0, max_steps=40, gtol=np.inf, restarts=0)
    assert np.all(loose.grad_norm > 0)
