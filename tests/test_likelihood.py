"""Cutout likelihood: design matrix, linear solve, log-likelihood, image-position term.

References and tolerances:

- model cutouts vs lenstronomy 1.14.2 ``ImageModel`` (full-frame evaluation, compared on
  rectangular cutouts at least one PSF margin from the frame edge): the lensed extended light
  is the same linear map of the same surface brightness, so it agrees to rounding where
  lenstronomy's lens is analytic (EPL + SHEAR: asserted 1e-9 of the peak) and to its NIE core
  (1e-10 arcsec, deflections ~1e-8) for ``CURVED_ARC_TAN_DIFF`` (asserted 1e-6 of the peak);
  point sources: lenstronomy interpolates a supersampled PSF (``point_source_supersampling
  _factor=11``), we integrate it exactly: ~3e-4 of the peak (asserted 1e-3);
- log-likelihood vs ``ImageLinearFit.likelihood_data_given_model`` on the same data and mask:
  extended source only, measured 3e-10 relative (asserted 1e-9: same columns); with point
  sources the rendering difference above moves log L by 9e-5 relative at lenstronomy's
  point-source supersampling 11 and 2.4e-5 at 31 (used; asserted 1e-4);
- the image-position term vs lenstronomy's ``source_position_likelihood`` and
  ``image_position_likelihood``: EPL + SHEAR has an analytic Hessian there, 1e-8 relative;
- gradients vs central finite differences (h = 1e-6, float64): 1e-5 relative.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import lenstronomy.Util.param_util as param_util
import lenstronomy.Util.simulation_util as sim_util
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree
from lenstronomy.Data.imaging_data import ImageData
from lenstronomy.Data.psf import PSF
from lenstronomy.ImSim.image_linear_solve import ImageLinearFit
from lenstronomy.ImSim.image_model import ImageModel
from lenstronomy.LensModel.lens_model import LensModel
from lenstronomy.LightModel.light_model import LightModel
from lenstronomy.PointSource.point_source import PointSource
from lenstronomy.Sampling.Likelihoods.position_likelihood import PositionLikelihood

import jaxcab  # noqa: F401  (float64)
from jaxcab.imaging.cutouts import Cutout, cutout_mask, make_cutouts, stack_cutouts
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel, add_noise
from jaxcab.imaging.psf import GaussianPSF
from jaxcab.lensing import cab_from_lens
from jaxcab.light.point_source import PointSources
from jaxcab.light.sersic import Sersic
from jaxcab.light.shapelets import Shapelets
from jaxcab.likelihood import (
    ImagePositions,
    PerCutout,
    design_matrix,
    image_position_chi2,
    log_likelihood,
    make_data,
    make_problem,
    per_cutout,
    render_cutouts,
    solve_weighted,
    with_amplitudes,
)
from jaxcab.likelihood.simulate import simulate_image
from jaxcab.mass.curved_arc import CurvedArcSIE
from jaxcab.mass.epl import EPL
from jaxcab.mass.shear import Shear
from jaxcab.mass.sis import SIS
from jaxcab.solve import solve_lens_equation

FWHM = 2.0 * np.sqrt(2.0 * np.log(2.0))
FRAME = PixelGrid(80, 80)
PSF_ = GaussianPSF(0.08)
NOISE = NoiseModel()
BETA = (0.03, -0.02)
LENS = EPL(1.0, 1.0, 0.75, 0.4) + Shear(0.05, 1.0)
N_MAX = 5


# --------------------------------------------------------------------------------- set-up
@pytest.fixture(scope="module")
def images():
    im = solve_lens_equation(LENS, *BETA, min_magnification=0.5)
    assert len(im) == 4
    return im


@pytest.fixture(scope="module")
def truth(images):
    rng = np.random.default_rng(2024)
    coeffs = rng.choice([-1.0, 1.0], 21) * rng.uniform(1.0, 4.0, 21)
    source = Sersic(20.0, 0.15, 1.5, 0.7, 0.3, *BETA, b_n="approx") + Shapelets(
        N_MAX, 0.1, *BETA, coeffs
    )
    ps = PointSources(images.x, images.y, 5.0 * np.abs(images.magnification))
    cutouts = make_cutouts(FRAME, images.x, images.y, size=20)
    return source, ps, cutouts


def fit_source(source):
    """The source as a fit sees it: amplitudes to be solved (shapelet coefficients None)."""
    sersic, shp = source[0], source[1]
    return eqx.tree_at(lambda s: s.amp, sersic, jnp.asarray(1.0)) + Shapelets(
        shp.n_max, shp.beta, shp.center_x, shp.center_y
    )


def true_amplitudes(source, ps):
    return np.concatenate([np.asarray(source.amplitudes), np.asarray(ps.amp)])


def lt_data(image=None):
    kw = sim_util.data_configure_simple(FRAME.nx, FRAME.pixel_scale, 1428.0, 0.0058)
    if image is not None:
        kw["image_data"] = np.asarray(image)
    return ImageData(**kw)


def lt_lens_kwargs(lens=LENS):
    epl, shear = lens[0], lens[1]
    e1, e2 = param_util.phi_q2_ellipticity(float(epl.phi), float(epl.q))
    return [
        dict(
            theta_E=float(epl.theta_E),
            gamma=float(epl.t) + 1.0,
            e1=e1,
            e2=e2,
            center_x=float(epl.center_x),
            center_y=float(epl.center_y),
        ),
        dict(gamma1=float(shear.gamma1), gamma2=float(shear.gamma2)),
    ]


def lt_source_kwargs(source):
    sersic, shp = source[0], source[1]
    e1, e2 = param_util.phi_q2_ellipticity(float(sersic.phi), float(sersic.q))
    return [
        dict(
            amp=float(sersic.amp),
            R_sersic=float(sersic.R_sersic),
            n_sersic=float(sersic.n_sersic),
            e1=e1,
            e2=e2,
            center_x=float(sersic.center_x),
            center_y=float(sersic.center_y),
        ),
        dict(
            n_max=shp.n_max,
            beta=float(shp.beta),
            center_x=float(shp.center_x),
            center_y=float(shp.center_y),
            amp=np.asarray(shp.coefficients) if shp.coefficients is not None else None,
        ),
    ]


def lt_ps_kwargs(ps):
    return [
        dict(ra_image=np.asarray(ps.x), dec_image=np.asarray(ps.y), point_amp=np.asarray(ps.amp))
    ]


def lt_model_kwargs(s, lens_list=("EPL", "SHEAR"), with_ps=True, ps_supersampling=11):
    lens_model = LensModel(list(lens_list))
    numerics = dict(supersampling_factor=s, point_source_supersampling_factor=ps_supersampling)
    kw = dict(
        lens_model_class=lens_model,
        source_model_class=LightModel(["SERSIC_ELLIPSE", "SHAPELETS"]),
        kwargs_numerics=numerics,
    )
    if with_ps:
        kw["point_source_class"] = PointSource(
            ["LENSED_POSITION"], lens_model=lens_model, fixed_magnification_list=[False]
        )
    return kw


def check_inside(cutouts, margin):
    for c in cutouts:
        assert c.row0 >= margin and c.col0 >= margin
        assert c.row0 + c.ny <= FRAME.ny - margin and c.col0 + c.nx <= FRAME.nx - margin


ll_eager = log_likelihood.__wrapped__
design_jit = eqx.filter_jit(design_matrix)  # one compilation per structure, shared by tests


def arc_and_total(problem, lens, source, ps):
    """Model cutouts without and with the point sources, from one design matrix."""
    cols = np.asarray(design_jit(problem, lens, fit_source(source), ps))
    amps = true_amplitudes(source, ps)
    n_src = source.n_linear
    arc = np.tensordot(amps[:n_src], cols[:n_src], axes=1)
    return arc, arc + np.tensordot(amps[n_src:], cols[n_src:], axes=1)


# ------------------------------------------------------------------- model vs lenstronomy
@pytest.mark.parametrize("s", [3])
def test_macromodel_cutouts_match_lenstronomy(truth, s):
    source, ps, cutouts = truth
    problem = make_problem(FRAME, cutouts, PSF_, s)
    check_inside(cutouts, problem.margin)
    psf_l = PSF(psf_type="GAUSSIAN", fwhm=0.08 * FWHM)
    ref = {}
    for with_ps in (False, True):
        im = ImageModel(lt_data(), psf_l, **lt_model_kwargs(s, with_ps=with_ps))
        kw_ps = lt_ps_kwargs(ps) if with_ps else None
        img = im.image(lt_lens_kwargs(), lt_source_kwargs(source), kwargs_ps=kw_ps)
        ref[with_ps] = np.asarray(stack_cutouts(img, cutouts)[0])
    arc, total = arc_and_total(problem, LENS, source, ps)
    err_arc = np.max(np.abs(arc - ref[False])) / ref[False].max()
    err_tot = np.max(np.abs(total - ref[True])) / ref[True].max()
    assert err_arc < 1e-9, err_arc
    assert err_tot < 1e-3, err_tot
    # the simulation of the full frame gives the same cutout pixels
    sim = simulate_image(
        LENS,
        source,
        ps,
        FRAME,
        PSF_,
        NOISE,
        key=jax.random.key(0),
        supersampling=s,
        cutouts=cutouts,
    )
    np.testing.assert_allclose(sim.cutouts.model, total, rtol=0, atol=1e-12 * total.max())


def _lt_cab_kwargs(cab, k):
    sg = np.sign(float(cab.s_tan[k]))
    return [
        dict(
            tangential_stretch=float(cab.lambda_tan[k]),
            radial_stretch=float(cab.lambda_rad[k]),
            curvature=abs(float(cab.s_tan[k])),
            direction=float(cab.phi_tan[k]) - sg * np.pi / 2,
            dtan_dtan=sg * float(cab.dtan_lambda_tan[k]) / float(cab.lambda_tan[k]),
            center_x=float(cab.x0[k]),
            center_y=float(cab.y0[k]),
        ),
        dict(alpha_x=float(cab.alpha0_x[k]), alpha_y=float(cab.alpha0_y[k])),
    ]


@pytest.mark.parametrize("s", [2])
def test_cab_cutouts_match_lenstronomy(truth, images, s):
    """Four CurvedArcSIE (+ shift), one per cutout, one shared source: each cutout equals a
    lenstronomy ImageModel with that cutout's CURVED_ARC_TAN_DIFF + SHIFT lens."""
    source, ps, cutouts = truth
    cab = cab_from_lens(LENS, images.x, images.y)
    problem = make_problem(FRAME, cutouts, PSF_, s)
    check_inside(cutouts, problem.margin)
    arc, total = arc_and_total(problem, PerCutout(cab), source, ps)
    psf_l = PSF(psf_type="GAUSSIAN", fwhm=0.08 * FWHM)
    for k in (0, 2):  # two of the four, to stay fast
        kw = lt_model_kwargs(s, ("CURVED_ARC_TAN_DIFF", "SHIFT"))
        im = ImageModel(lt_data(), psf_l, **kw)
        ref = im.image(_lt_cab_kwargs(cab, k), lt_source_kwargs(source), kwargs_ps=lt_ps_kwargs(ps))
        ref_arc = im.image(_lt_cab_kwargs(cab, k), lt_source_kwargs(source), point_source_add=False)
        ref = cutouts[k].extract(ref)
        ref_arc = cutouts[k].extract(ref_arc)
        err_arc = np.max(np.abs(arc[k] - ref_arc)) / ref_arc.max()
        err_tot = np.max(np.abs(total[k] - ref)) / ref.max()
        assert err_arc < 1e-6, err_arc
        assert err_tot < 1e-3, err_tot
    # per_cutout stacks lenses; PerCutout[k] is lens k
    two = per_cutout([cab_from_lens(LENS, images.x[k], images.y[k]) for k in (0, 1)])
    assert two.n == 2 and float(two[1].x0) == float(images.x[1])
    np.testing.assert_allclose(two[0].lambda_tan, cab.lambda_tan[0], rtol=1e-12)


# ----------------------------------------------------------------------------- linear solve
@pytest.fixture(scope="module")
def mock(truth):
    """Noiseless and noisy (3 realisations) cutout data, s = 1."""
    source, ps, cutouts = truth
    sim = simulate_image(
        LENS,
        source,
        ps,
        FRAME,
        PSF_,
        NOISE,
        key=jax.random.key(3),
        supersampling=1,
        cutouts=cutouts,
        n_realizations=3,
    )
    problem = make_problem(FRAME, cutouts, PSF_, 1)
    return problem, sim


def test_solve_recovers_noiseless_amplitudes(truth, mock):
    source, ps, _ = truth
    problem, sim = mock
    res = log_likelihood(
        problem, make_data(problem, sim.model, NOISE), LENS, fit_source(source), ps
    )
    a_true = true_amplitudes(source, ps)
    np.testing.assert_allclose(res.amplitudes, a_true, rtol=1e-6)
    assert res.chi2 < 1e-12 and not res.ill_conditioned and not np.any(res.degenerate)
    assert 1e2 < res.condition_number < 1e6, res.condition_number  # measured 2.6e3
    np.testing.assert_allclose(res.model, sim.cutouts.model, atol=1e-10 * sim.model.max())
    src_fit, ps_fit = with_amplitudes(fit_source(source), ps, res.amplitudes)
    np.testing.assert_allclose(src_fit.amplitudes, source.amplitudes, rtol=1e-6)
    np.testing.assert_allclose(ps_fit.amp, ps.amp, rtol=1e-6)


def test_solve_weighted_against_lstsq(rng):
    cols = rng.normal(size=(6, 200)) * np.logspace(-3, 2, 6)[:, None]
    d, w = rng.normal(size=200), rng.uniform(0.5, 2.0, 200)
    sol = solve_weighted(jnp.asarray(cols), jnp.asarray(d), jnp.asarray(w), ridge=0.0)
    ref = np.linalg.lstsq((cols * np.sqrt(w)).T, d * np.sqrt(w), rcond=None)[0]
    np.testing.assert_allclose(sol.amplitudes, ref, rtol=1e-10)
    m = (cols * w) @ cols.T
    np.testing.assert_allclose(sol.log_det_M, np.linalg.slogdet(m)[1], rtol=1e-12)
    ms = m / np.sqrt(np.outer(np.diag(m), np.diag(m)))
    np.testing.assert_allclose(sol.condition_number, np.linalg.cond(ms), rtol=1e-6)
    # a collinear pair: finite, flagged through the condition number
    cols2 = np.vstack([cols, cols[:1] * 3.0])
    sol2 = solve_weighted(jnp.asarray(cols2), jnp.asarray(d), jnp.asarray(w))
    assert np.all(np.isfinite(sol2.amplitudes)) and sol2.condition_number > 1e12
    fit = sol2.amplitudes @ cols2
    np.testing.assert_allclose(fit, ref @ cols, atol=1e-6)
    # a zero column: dropped (amplitude 0), flagged, the rest and log det M unchanged
    cols3 = np.vstack([cols, np.zeros(200)])
    sol3 = solve_weighted(jnp.asarray(cols3), jnp.asarray(d), jnp.asarray(w), ridge=0.0)
    assert sol3.degenerate.tolist() == [False] * 6 + [True] and sol3.amplitudes[-1] == 0.0
    np.testing.assert_allclose(sol3.amplitudes[:6], ref, rtol=1e-10)
    np.testing.assert_allclose(sol3.log_det_M, sol.log_det_M, rtol=1e-12)
    np.testing.assert_allclose(sol3.condition_number, sol.condition_number, rtol=1e-6)


# ------------------------------------------------------------------ likelihood values
@pytest.mark.parametrize("with_ps", [False, True])
@pytest.mark.parametrize("marginalize", [False, True])
def test_log_likelihood_matches_lenstronomy(truth, mock, with_ps, marginalize):
    source, ps, cutouts = truth
    problem, sim = mock
    check_inside(cutouts, problem.margin)
    data_frame = np.asarray(sim.data[1])
    fit = ImageLinearFit(
        lt_data(data_frame),
        PSF(psf_type="GAUSSIAN", fwhm=0.08 * FWHM),
        likelihood_mask=cutout_mask(FRAME, cutouts),
        **lt_model_kwargs(1, with_ps=with_ps, ps_supersampling=31),
    )
    kw_src = lt_source_kwargs(fit_source(source))
    kw_src[1]["amp"] = np.ones(21)
    ref, param = fit.likelihood_data_given_model(
        lt_lens_kwargs(),
        kw_src,
        None,
        lt_ps_kwargs(ps) if with_ps else None,
        source_marg=marginalize,
    )
    res = log_likelihood(
        problem,
        make_data(problem, data_frame, NOISE),
        LENS,
        fit_source(source),
        ps if with_ps else None,
        marginalize=marginalize,
    )
    tol = 1e-4 if with_ps else 1e-9
    assert abs(float(res.log_likelihood) - ref) < tol * abs(ref), (float(res.log_likelihood), ref)
    if not with_ps:
        np.testing.assert_allclose(res.amplitudes, param, rtol=1e-7)


def test_chi2_per_pixel_is_one_at_the_truth(truth, mock):
    source, ps, _ = truth
    problem, sim = mock
    res = log_likelihood(problem, make_data(problem, sim.data, NOISE), LENS, fit_source(source), ps)
    n = problem.n_pixels
    assert res.chi2.shape == (3,)
    expected = 1.0 - 26 / n  # 26 fitted amplitudes
    assert np.all(np.abs(res.chi2 / n - expected) < 4 * np.sqrt(2.0 / n)), res.chi2 / n


# -------------------------------------------------------------------- image positions
def test_image_position_term_matches_lenstronomy(truth, rng):
    _, ps, _ = truth
    moved = PointSources(ps.x + rng.normal(0, 0.005, 4), ps.y + rng.normal(0, 0.005, 4), ps.amp)
    x_obs, y_obs = np.asarray(ps.x), np.asarray(ps.y)
    sigma = 0.004
    lens_model = LensModel(["EPL", "SHEAR"])
    pl = PositionLikelihood(
        PointSource(["LENSED_POSITION"], lens_model=lens_model),
        image_position_uncertainty=sigma,
        image_position_likelihood=True,
        ra_image_list=[x_obs],
        dec_image_list=[y_obs],
    )
    kw_ps = lt_ps_kwargs(moved)
    ref_src = pl.source_position_likelihood(lt_lens_kwargs(), kw_ps, sigma)
    ref_img = pl.image_position_likelihood(kw_ps, lt_lens_kwargs(), sigma)
    chi_src, chi_img = image_position_chi2(LENS, moved, ImagePositions(sigma, x_obs, y_obs))
    np.testing.assert_allclose(-0.5 * chi_src, ref_src, rtol=1e-8)
    np.testing.assert_allclose(-0.5 * chi_img, ref_img, rtol=1e-10)
    # the true images map to one source: ~0; per-cutout CAB lenses from the lens: ~0 too
    assert image_position_chi2(LENS, ps, ImagePositions())[0] < 1e-6
    cab = PerCutout(cab_from_lens(LENS, ps.x, ps.y))
    assert image_position_chi2(cab, ps, ImagePositions())[0] < 1e-6
    # a CAB model with a wrong shift alpha0 in cutout 2 moves beta_2
    bad = eqx.tree_at(lambda c: c.lens.alpha0_x, cab, cab.lens.alpha0_x.at[2].add(0.01))
    assert image_position_chi2(bad, ps, ImagePositions())[0] > 10.0


# ---------------------------------------------------------------------- gradients
def _value_fn(problem, models, **kw):
    """The log-likelihood as a function of all array fields (flattened) and the data."""
    arrays, static = eqx.partition(models, eqx.is_array)
    flat, unravel = ravel_pytree(arrays)

    @jax.jit
    def f(p, data):
        lens, src, ps = eqx.combine(unravel(p), static)
        return log_likelihood(problem, data, lens, src, ps, **kw).log_likelihood

    return f, flat, unravel


@pytest.fixture(scope="module")
def macro_value(truth, mock):
    source, ps, _ = truth
    problem, sim = mock
    f, p0, unravel = _value_fn(problem, (LENS, fit_source(source), ps), positions=ImagePositions())
    return f, jax.jit(jax.grad(f)), p0, unravel


def test_gradient_vanishes_at_the_truth(mock, macro_value):
    problem, sim = mock
    f, grad, p0, _ = macro_value
    data = make_data(problem, sim.model, NOISE)
    g0 = grad(p0, data)
    g1 = grad(p0 + 1e-3 * jnp.sign(p0), data)
    assert np.all(np.isfinite(g0))
    assert np.max(np.abs(g0)) < 1e-6 * np.max(np.abs(g1)), (np.max(np.abs(g0)), np.max(np.abs(g1)))


def _check_directional(f, grad, p0, data, rng, n_dir=3, h=1e-6):
    """grad . v against central differences along random directions v (all fields at once)."""
    g = np.asarray(grad(p0, data))
    assert np.all(np.isfinite(g))
    for _ in range(n_dir):
        v = rng.normal(size=p0.size) * (1.0 + np.abs(np.asarray(p0))) * 0.1
        fd = (f(p0 + h * v, data) - f(p0 - h * v, data)) / (2 * h)
        np.testing.assert_allclose(g @ v, fd, rtol=1e-5)
    return g


def test_gradients_match_finite_differences_macromodel(mock, macro_value, rng):
    problem, sim = mock
    f, grad, p0, unravel = macro_value
    # away from the truth: every parameter moved, noiseless data
    p1 = p0 + 1e-3 * jnp.asarray(rng.normal(size=p0.size))
    g = _check_directional(f, grad, p1, make_data(problem, sim.model, NOISE), rng)
    # the solved amplitudes' fields do not enter: exactly zero gradient
    grads = unravel(jnp.asarray(g))
    assert float(grads[1][0].amp) == 0.0 and np.all(np.asarray(grads[2].amp) == 0.0)
    assert np.all(np.abs(np.asarray(grads[2].x)) > 0)  # the point-source positions do


def test_point_source_outside_all_cutouts_is_degenerate(truth, mock, macro_value):
    """A point source outside every cutout: zero column, amplitude 0, flagged, no NaN."""
    source, ps, _ = truth
    problem, sim = mock
    f, grad, p0, unravel = macro_value
    arrays = unravel(p0)
    far = eqx.tree_at(
        lambda m: (m[2].x, m[2].y),
        arrays,
        (arrays[2].x.at[-1].set(1.9), arrays[2].y.at[-1].set(1.9)),
    )
    p_far = ravel_pytree(far)[0]
    data = make_data(problem, sim.data[0], NOISE)
    assert np.isfinite(f(p_far, data)) and np.all(np.isfinite(grad(p_far, data)))
    ps_far = PointSources(far[2].x, far[2].y, ps.amp)
    res = log_likelihood(problem, data, LENS, fit_source(source), ps_far)
    assert res.degenerate.tolist() == [False] * 25 + [True]
    assert bool(res.ill_conditioned) and res.amplitudes[-1] == 0.0
    assert np.isfinite(res.log_likelihood)


def test_gradients_match_finite_differences_cab(truth, mock, images, rng):
    """Four per-cutout CurvedArcSIE, marginalised amplitudes, image-position term."""
    source, ps, _ = truth
    problem, sim = mock
    moved = PointSources(ps.x + 0.003, ps.y - 0.002, ps.amp)
    lens = PerCutout(cab_from_lens(LENS, images.x, images.y))
    f, p0, unravel = _value_fn(
        problem, (lens, fit_source(source), moved), positions=ImagePositions(), marginalize=True
    )
    g = _check_directional(f, jax.jit(jax.grad(f)), p0, make_data(problem, sim.data[0], NOISE), rng)
    grads = unravel(jnp.asarray(g))
    assert np.all(np.abs(np.asarray(grads[0].lens.lambda_tan)) > 0)


# ---------------------------------------------------------- jit, vmap, batching, tracing
def test_jit_equals_eager_and_batches_equal_loops(truth, mock):
    source, ps, _ = truth
    problem, sim = mock
    src = fit_source(source)
    batch = make_data(problem, sim.data, NOISE)
    singles = [make_data(problem, d, NOISE) for d in sim.data]
    res_b = log_likelihood(problem, batch, LENS, src, ps)
    loop = [log_likelihood(problem, d, LENS, src, ps) for d in singles]
    for k in range(3):
        np.testing.assert_allclose(res_b.log_likelihood[k], loop[k].log_likelihood, rtol=1e-12)
        np.testing.assert_allclose(res_b.amplitudes[k], loop[k].amplitudes, rtol=1e-10)
    # vmap over realisations (the data axis) and over a parameter batch
    stacked = jax.tree.map(lambda *v: jnp.stack(v), *singles)
    vm = eqx.filter_jit(eqx.filter_vmap(lambda d: log_likelihood(problem, d, LENS, src, ps)))
    np.testing.assert_allclose(vm(stacked).log_likelihood, res_b.log_likelihood, rtol=1e-12)
    t_e = jnp.array([0.99, 1.0, 1.02])

    def by_theta(te):
        lens = eqx.tree_at(lambda l_: l_[0].theta_E, LENS, te)
        return log_likelihood(problem, singles[0], lens, src, ps).log_likelihood

    vp = jax.jit(jax.vmap(by_theta))(t_e)
    np.testing.assert_allclose(vp, [by_theta(t) for t in t_e], rtol=1e-12)


def test_jit_equals_eager(truth, mock):
    """Op by op (no jit) on one small cutout with a cheap model: the same numbers."""
    source, ps, cutouts = truth
    problem = make_problem(FRAME, cutouts[:1], PSF_, 1)
    data = make_data(problem, mock[1].data[0], NOISE)
    lens = SIS(1.0)
    src = Sersic(1.0, 0.15, 1.5, 0.7, 0.3, *BETA)
    one = PointSources(ps.x[:1], ps.y[:1], ps.amp[:1])
    with jax.disable_jit():
        eager = ll_eager(problem, data, lens, src, one, marginalize=True)
    jitted = log_likelihood(problem, data, lens, src, one, marginalize=True)
    np.testing.assert_allclose(eager.log_likelihood, jitted.log_likelihood, rtol=1e-12)
    np.testing.assert_allclose(eager.amplitudes, jitted.amplitudes, rtol=1e-10)


class CountingSIS(SIS):
    """An SIS that counts how often its deflection is traced."""

    def deflection(self, x, y):
        CountingSIS.calls += 1
        return super().deflection(x, y)


def test_no_retrace_on_new_data(truth, mock):
    source, ps, _ = truth
    problem, sim = mock
    CountingSIS.calls = 0
    lens = CountingSIS(1.0)
    for d in sim.data:
        log_likelihood(problem, make_data(problem, d, NOISE), lens, fit_source(source), ps)
    assert CountingSIS.calls == 1
    log_likelihood(
        problem, make_data(problem, sim.data[0], NOISE), CountingSIS(0.9), fit_source(source), ps
    )
    assert CountingSIS.calls == 1  # new parameter values, same shapes: no retrace


# ------------------------------------------------------------------------- bad input
def test_bad_input(truth, mock, images):
    source, ps, cutouts = truth
    problem, sim = mock
    with pytest.raises(ValueError, match="noise map shape"):
        make_data(problem, sim.data[0], NOISE, noise_map=np.ones((10, 10)))
    with pytest.raises(ValueError, match="noise map must be > 0"):
        make_data(problem, sim.data[0], NOISE, noise_map=np.zeros(FRAME.shape))
    with pytest.raises(ValueError, match="NaN"):
        make_data(problem, np.full(FRAME.shape, np.nan), NOISE)
    with pytest.raises(ValueError, match="neither a frame"):
        make_data(problem, np.zeros((3, 7, 7)), NOISE)
    with pytest.raises(ValueError, match="sigma_bkg"):
        NoiseModel(0.0, 1000.0)
    with pytest.raises(ValueError, match="sigma"):
        ImagePositions(-0.004)
    with pytest.raises(ValueError, match="off the"):
        make_problem(FRAME, [Cutout(70, 70, 20)], PSF_)
    with pytest.raises(ValueError, match="overlap"):
        make_problem(FRAME, [Cutout(10, 10, 20), Cutout(25, 25, 20)], PSF_)
    with pytest.raises(ValueError, match="PerCutout holds"):
        cab = cab_from_lens(LENS, images.x[:3], images.y[:3])
        log_likelihood(
            problem, make_data(problem, sim.data[0], NOISE), PerCutout(cab), fit_source(source), ps
        )
    with pytest.raises(ValueError, match="leading"):
        PerCutout(CurvedArcSIE(0.5, 0.5, 1.0, 3.0, 1.0, 0.3, 0.1))
    with pytest.raises(ValueError, match="one type"):
        per_cutout([SIS(1.0), Shear(0.1, 0.0)])


def test_data_with_noise_map_uses_it_for_both_variances(truth, mock):
    source, ps, _ = truth
    problem, sim = mock
    rms = np.full(FRAME.shape, 0.05)
    data = make_data(problem, sim.data[0], NOISE, noise_map=rms)
    res = log_likelihood(problem, data, LENS, fit_source(source), ps)
    cols = design_jit(problem, LENS, fit_source(source), ps).reshape(26, -1)
    d = np.asarray(data.data).ravel()
    m = np.asarray(problem.mask).ravel()
    a = np.linalg.lstsq(np.asarray(cols)[:, m].T, d[m], rcond=None)[0]
    np.testing.assert_allclose(res.amplitudes, a, rtol=1e-7)
    chi2 = np.sum((a @ np.asarray(cols)[:, m] - d[m]) ** 2) / 0.05**2
    np.testing.assert_allclose(res.chi2, chi2, rtol=1e-9)
    # the returned model is the rendering with the solved amplitudes
    src_fit, ps_fit = with_amplitudes(fit_source(source), ps, res.amplitudes)
    rendered = eqx.filter_jit(render_cutouts)(problem, LENS, src_fit, ps_fit)
    np.testing.assert_allclose(res.model, rendered, rtol=0, atol=1e-12 * float(rendered.max()))
    noisy = add_noise(jax.random.key(9), sim.model, NOISE)
    assert make_data(problem, noisy, NOISE).fixed_variance is None


# ------------------------------------------------------------------ blocked design matrix
def _unblocked_source_columns(problem, lens, source):
    """The design matrix's source columns, ray-shooting whole cutouts at once (vmap)."""
    from jaxcab.lensing import ray_shoot

    if isinstance(lens, PerCutout):
        bx, by = jax.vmap(ray_shoot)(lens.lens, problem.x, problem.y)
    else:
        bx, by = jax.vmap(lambda x, y: ray_shoot(lens, x, y))(problem.x, problem.y)
    return problem.apply_blur(source.basis(bx, by))


def _blocked_case(truth, images, s, cab):
    source, _, cutouts = truth
    problem = make_problem(FRAME, cutouts, PSF_, s)
    lens = PerCutout(cab_from_lens(LENS, images.x, images.y)) if cab else LENS
    return problem, lens, fit_source(source)


@pytest.mark.parametrize("s,cab", [(3, False), (2, True)])
def test_blocked_source_columns_equal_unblocked(truth, images, s, cab):
    """Ray shooting in row blocks gives the values of the unblocked evaluation."""
    from jaxcab.likelihood.design import BLOCK_POINTS, source_columns

    problem, lens, src = _blocked_case(truth, images, s, cab)
    assert problem.x[0].size > BLOCK_POINTS  # several blocks per cutout
    got = eqx.filter_jit(source_columns)(problem, lens, src)
    want = eqx.filter_jit(_unblocked_source_columns)(problem, lens, src)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * float(jnp.max(jnp.abs(want))))


@pytest.mark.slow
@pytest.mark.parametrize("s,cab", [(3, False), (2, True)])
def test_blocked_source_columns_gradients_equal_unblocked(truth, images, s, cab):
    """Gradients (lens and source) through the ray-shooting blocks equal the unblocked ones."""
    from jaxcab.likelihood.design import source_columns

    problem, lens, src = _blocked_case(truth, images, s, cab)
    w = jnp.linspace(-1.0, 2.0, problem.mask.size).reshape(problem.mask.shape)

    def scalar(fn):
        return lambda lens, src: jnp.sum(w * jnp.sum(fn(problem, lens, src), axis=0))

    g_got = eqx.filter_jit(eqx.filter_grad(scalar(source_columns)))(lens, src)
    g_want = eqx.filter_jit(eqx.filter_grad(scalar(_unblocked_source_columns)))(lens, src)
    for a, b in zip(jax.tree.leaves(g_got), jax.tree.leaves(g_want), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12 * float(jnp.max(jnp.abs(b))))
