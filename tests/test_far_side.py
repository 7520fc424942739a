"""Far-side masks (jaxcab.fit.far_side), pixel exclusion in the likelihood
(jaxcab.likelihood.exclude_pixels) and fit_cab(exclude=...) on the small test mock."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import far_side_mask, fit_cab
from jaxcab.imaging.cutouts import Cutout
from jaxcab.imaging.grid import PixelGrid
from jaxcab.lensing import magnification
from jaxcab.likelihood import exclude_pixels, log_likelihood, make_data, problem_for
from jaxcab.mass.sis import SIS
from jaxcab.mocks import make_mock


@pytest.fixture(scope="module")
def mock():
    return make_mock("baseline", "cross", 1e4, seed=3, theta_E=1.5, n_pix=90, cutout_size=16,
                     supersampling=1, source="sersic", source_size_scale=0.3)


def test_far_side_mask_marks_the_other_parity_inside_each_cutout():
    frame = PixelGrid(60, 60, 0.05)  # 3" across, centred on the lens
    lens = SIS(theta_E=1.0)
    # an image just outside the Einstein ring (mu > 0) and one inside it (mu < 0)
    x_img, y_img = np.array([1.05, -0.0]), np.array([0.0, -0.9])
    cuts = (Cutout(20, 41, 16), Cutout(2, 22, 16))
    m = far_side_mask(frame, cuts, lens, x_img, y_img)
    xs, ys = (np.asarray(a) for a in frame.coordinates())
    mu = np.asarray(magnification(lens, jnp.asarray(xs), jnp.asarray(ys)))
    inside = np.zeros(frame.shape, bool)
    for c in cuts:
        inside[c.rows, c.cols] = True
    assert not m[~inside].any()
    # cutout 0 (mu > 0 at its image): marked where mu < 0, i.e. r < theta_E
    c0 = cuts[0]
    np.testing.assert_array_equal(m[c0.rows, c0.cols], mu[c0.rows, c0.cols] < 0)
    np.testing.assert_array_equal(m[cuts[1].rows, cuts[1].cols], mu[cuts[1].rows, cuts[1].cols] > 0)
    assert 0 < m[c0.rows, c0.cols].sum() < c0.ny * c0.nx
    with pytest.raises(ValueError, match="one image per cutout"):
        far_side_mask(frame, cuts, lens, x_img[:1], y_img[:1])
    with pytest.raises(ValueError, match="no parity"):
        far_side_mask(frame, cuts, lens, np.array([1.0, 0.0]), np.array([0.0, -0.9]))


def test_exclude_pixels_shrinks_the_likelihood_mask_only(mock):
    problem = problem_for(mock)
    ex = np.zeros(mock.frame.shape, bool)
    c = mock.cutouts[2]
    ex[c.row0: c.row0 + 3, c.col0: c.col0 + c.nx] = True  # its first 3 rows
    ex[0, 0] = True                                        # outside every cutout: no effect
    q = exclude_pixels(problem, ex)
    lost = np.asarray(problem.mask) & ~np.asarray(q.mask)
    assert lost.sum() == 3 * c.nx and lost[2].sum() == 3 * c.nx and lost[2][:3].all()
    assert np.array_equal(np.asarray(q.x), np.asarray(problem.x))  # geometry unchanged
    with pytest.raises(ValueError, match="boolean frame mask"):
        exclude_pixels(problem, ex[:-1])
    with pytest.raises(ValueError, match="boolean frame mask"):
        exclude_pixels(problem, ex.astype(float))
    full = np.zeros(mock.frame.shape, bool)
    full[c.rows, c.cols] = True
    with pytest.raises(ValueError, match=r"without pixels: cutouts \[2\]"):
        exclude_pixels(problem, full)
    # the likelihood counts only the pixels kept: chi² over fewer pixels, n_pixels smaller
    from jaxcab.fit import cab_init

    setup, params = cab_init(mock, "truth")
    args = setup.build({k: jnp.asarray(v) for k, v in params.items()})
    r_all = log_likelihood(problem, make_data(problem, mock.data, mock.noise), *args)
    r_cut = log_likelihood(q, make_data(q, mock.data, mock.noise), *args)
    assert int(r_all.n_pixels) - int(r_cut.n_pixels) == 3 * c.nx
    assert float(r_cut.chi2) < float(r_all.chi2)


@pytest.mark.slow
def test_fit_cab_exclude(mock):
    none = fit_cab(mock, 2, "truth", max_steps=5)
    same = fit_cab(mock, 2, "truth", max_steps=5, exclude=np.zeros(mock.frame.shape, bool))
    np.testing.assert_array_equal(none.per_realization, same.per_realization)
    assert none.excluded_pixels == 0 == same.excluded_pixels
    t = mock.truth
    expect = far_side_mask(mock.frame, mock.cutouts, mock.smooth_lens, t.x_images, t.y_images)
    far = fit_cab(mock, 2, "truth", max_steps=5, exclude="far_side")
    assert far.excluded_pixels == int(expect.sum()) > 0
    assert not np.array_equal(far.per_realization, none.per_realization)
    with pytest.raises(ValueError, match="exclude must be"):
        fit_cab(mock, 2, "truth", max_steps=5, exclude="near_side")
    with pytest.raises(ValueError, match="places the critical curves"):
        fit_cab(mock, 2, (none.model, none.init), max_steps=5,
                exclude="far_side")
