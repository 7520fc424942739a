"""Tests of jaxcab.fit.checks.cutout_check: cutouts remade at another size, the CAB check
across sizes."""

import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import cab_cutout_check, with_cutout_size
from jaxcab.fit._inputs import _problem_and_data
from jaxcab.imaging.cutouts import _quasar_pixels
from jaxcab.observation import Observation


def test_with_cutout_size_remakes_the_cutouts(mock):
    small = with_cutout_size(mock, 12)
    assert [max(c.ny, c.nx) for c in small.cutouts] == [12] * 4
    assert small.cutout_size == 12 and small.settings["cutout_size"] == 12
    assert mock.cutout_size == 16  # the original is untouched
    np.testing.assert_array_equal(small.data, mock.data)
    # the likelihood sees the new stacks: 4 x 12 x 12 pixels
    _, problem, _ = _problem_and_data(small)
    assert problem.shape == (4, 12, 12) and int(problem.mask.sum()) == 4 * 144
    # each quasar image stays inside its own cutout (the mocks' placement rule)
    rows, cols = _quasar_pixels(mock.frame, mock.truth.x_images, mock.truth.y_images)
    for c, i, j in zip(small.cutouts, rows, cols, strict=True):
        assert c.row0 <= i < c.row0 + c.ny and c.col0 <= j < c.col0 + c.nx
    assert [(c.row0, c.col0) for c in small.cutouts] != [(c.row0, c.col0) for c in mock.cutouts]
    obs12 = with_cutout_size(Observation.from_mock(mock), 12)
    assert isinstance(obs12, Observation) and obs12.cutouts == small.cutouts


def test_bad_input(mock):
    with pytest.raises(ValueError, match="min_size"):
        with_cutout_size(mock, 8)
    with pytest.raises(ValueError, match="integer"):
        with_cutout_size(mock, 12.5)
    with pytest.raises(TypeError, match="Mock or an Observation"):
        with_cutout_size(np.zeros((90, 90)), 12)
    with pytest.raises(ValueError, match="two distinct"):
        cab_cutout_check(mock, sizes=(16, 16))
    with pytest.raises(ValueError, match="two distinct"):
        cab_cutout_check(mock, sizes=(16,))


@pytest.mark.slow
def test_cab_cutout_check_runs_each_size(mock):
    lines = []
    check = cab_cutout_check(mock, sizes=(16, 12), n_realizations=3, max_steps=300,
                             log=lines.append)
    assert check.sizes == (16, 12) and len(check.results) == 2 and len(lines) == 2
    assert check.labels == ("16 px", "12 px") and check.covariance.shape == (6, 6)
    assert check.log_flux_ratios.shape == (2, 6) and check.shift.shape == (2, 2, 6)
    assert all(r.n_converged >= 2 for r in check.results)
    assert np.all(np.isfinite(check.sigma)) and np.all(check.sigma >= 0.03)  # >= sigma_s
    np.testing.assert_allclose(check.shift[0, 1], check.shift[1, 0])
    np.testing.assert_array_equal(np.diagonal(check.shift, axis1=0, axis2=1), 0.0)
    expected = np.abs(check.log_flux_ratios[0] - check.log_flux_ratios[1]) / np.sqrt(
        check.sigma[0] ** 2 + check.sigma[1] ** 2)
    np.testing.assert_allclose(check.shift[0, 1], expected)
    assert check.max_shift == pytest.approx(expected.max())
    # the two fits differ (other pixels), and the small, well-constrained mock is robust
    assert not np.allclose(*check.log_flux_ratios)
    assert check.max_shift < 3.0, check.shift[0, 1]
    truth = np.asarray(mock.truth.log_flux_ratios)
    assert np.all(np.abs(check.log_flux_ratios - truth) < 0.15)
