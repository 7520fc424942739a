"""Lens equation solver, critical curves, caustics.

References and tolerances: closed forms (SIS and SIS + sheet images and magnifications, the
SIS + shear tangential critical curve) to 1e-10; lenstronomy 1.14.2's analytical EPL(+shear)
solver (a 1-D root find, converged to ~1e-12 here) for image positions to 1e-6"; lenstronomy's
analytic ray shooting (residual <= 1e-10"), magnification (1e-7 relative: images can be close
to critical curves, where mu amplifies 1e-13 differences of the Hessian) and Hessian (det A and
the eigenvalues on critical curves to 1e-8); lenstronomy's grid solver for EPL + shear +
multipole; lenstronomy's critical_curve_caustics (marching squares on a 0.02" grid, not
refined) for the areas enclosed by the tangential curves (2e-3) and caustics (3e-2, cusps).
Sources are drawn well inside or outside the caustics, where lenstronomy's analytical solver is
reliable (very near a caustic it occasionally misses one image of a merging pair).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from lenstronomy.LensModel.lens_model import LensModel
from lenstronomy.LensModel.lens_model_extensions import LensModelExtensions
from lenstronomy.LensModel.Solver.lens_equation_solver import LensEquationSolver
from lenstronomy.Util.param_util import phi_q2_ellipticity

import jaxcab  # noqa: F401  (float64)
from jaxcab import lensing, solve
from jaxcab.mass.epl import EPL
from jaxcab.mass.multipoles import EllipticalMultipole
from jaxcab.mass.shear import Shear
from jaxcab.mass.sheet import ConvergenceSheet
from jaxcab.mass.sis import SIS

BRIGHT = 0.1  # |mu| above which an image counts as bright (quad images here have |mu| > 0.5)


# ---------------------------------------------------------------------------- helpers


def _kwargs(lens):
    """lenstronomy model list and kwargs of a jaxcab lens (SIS, EPL, Shear, multipole)."""
    names, kws = [], []
    comps = lens.components if hasattr(lens, "components") else (lens,)
    for c in comps:
        if isinstance(c, SIS):
            names.append("SIS")
            kws.append(
                dict(
                    theta_E=float(c.theta_E), center_x=float(c.center_x), center_y=float(c.center_y)
                )
            )
        elif isinstance(c, EPL):
            e1, e2 = phi_q2_ellipticity(float(c.phi), float(c.q))
            names.append("EPL")
            kws.append(
                dict(
                    theta_E=float(c.theta_E),
                    gamma=float(c.t) + 1.0,
                    e1=e1,
                    e2=e2,
                    center_x=float(c.center_x),
                    center_y=float(c.center_y),
                )
            )
        elif isinstance(c, Shear):
            names.append("SHEAR")
            kws.append(dict(gamma1=float(c.gamma1), gamma2=float(c.gamma2)))
        elif isinstance(c, EllipticalMultipole):
            assert float(c.phi) == 0.0  # lenstronomy 1.14.2 keeps the ellipse on the x axis
            names.append("MULTIPOLE_ELL")
            kws.append(
                dict(
                    m=c.m,
                    a_m=float(c.a_m) * float(c.theta_E),
                    phi_m=float(c.phi_m),
                    q=float(c.q),
                    center_x=float(c.center_x),
                    center_y=float(c.center_y),
                    r_E=float(c.theta_E),
                )
            )
        else:
            raise TypeError(type(c))
    return names, kws


def _random_epl_shear(rng):
    lens = EPL(
        theta_E=rng.uniform(1.0, 3.0),
        t=rng.uniform(0.8, 1.2),
        q=rng.uniform(0.5, 0.95),
        phi=rng.uniform(0.0, np.pi),
        center_x=rng.uniform(-0.2, 0.2),
        center_y=rng.uniform(-0.2, 0.2),
    )
    return lens + Shear(rng.uniform(0.0, 0.15), rng.uniform(0.0, np.pi))


def _sample_inside(rng, curve, inside=True, n_max=1000):
    """A random point inside (or just outside) a closed caustic."""
    lo, hi = curve.min(axis=0), curve.max(axis=0)
    mid = curve[:-1].mean(axis=0)
    for _ in range(n_max):
        if inside:
            b = rng.uniform(lo, hi)
        else:  # push a caustic point outwards from the centre of the caustic
            p = curve[rng.integers(len(curve))]
            b = mid + rng.uniform(1.1, 1.4) * (p - mid)
        if bool(solve.point_in_caustic(curve, b[0], b[1])) == inside:
            return b
    raise AssertionError("no sample found")


def _area(curve):
    x, y = curve[:, 0], curve[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _match(x, y, xr, yr):
    """Max distance between two image sets of equal size, matched to nearest neighbours."""
    assert len(x) == len(xr), (len(x), len(xr))
    d = np.hypot(np.asarray(x)[:, None] - xr[None, :], np.asarray(y)[:, None] - yr[None, :])
    j = d.argmin(axis=1)
    assert len(set(j.tolist())) == len(x)
    return d.min(axis=1).max(), j


def _check_images(im, beta, center, lenstronomy=None):
    """Residuals, parity, order; with ``lenstronomy = (model, kwargs)`` also the residual and
    magnification recomputed independently by lenstronomy (analytic for SIS, EPL, shear)."""
    assert np.all(im.residual <= 1e-10)
    np.testing.assert_array_equal(im.parity, np.sign(im.magnification).astype(int))
    angle = np.mod(np.arctan2(im.y - center[1], im.x - center[0]), 2 * np.pi)
    assert np.all(np.diff(angle) > 0)
    if lenstronomy is not None:
        model, kw = lenstronomy
        bx, by = model.ray_shooting(im.x, im.y, kw)
        assert np.hypot(bx - beta[0], by - beta[1]).max() <= 1e-10
        np.testing.assert_allclose(im.magnification, model.magnification(im.x, im.y, kw), rtol=1e-7)


# ---------------------------------------------------------------------------- closed forms


@pytest.mark.parametrize("kappa", [0.0, 0.2])
def test_sis_images_closed_form(rng, kappa):
    for _ in range(2):
        tE = rng.uniform(0.8, 2.0)
        # the sheet is centred on the origin: offset the SIS only without it
        cx, cy = rng.uniform(-0.3, 0.3, 2) * (kappa == 0.0)
        lens = SIS(tE, cx, cy) + ConvergenceSheet(kappa)
        for b in (rng.uniform(0.05, 0.9) * tE, rng.uniform(1.1, 1.5) * tE):
            phi = rng.uniform(0, 2 * np.pi)
            beta = np.array([cx + b * np.cos(phi), cy + b * np.sin(phi)])
            im = solve.solve_lens_equation(lens, *beta)
            # images on the line through the centre, signed coordinate r along beta:
            # (1 - kappa) r - theta_E sign(r) = |beta|; the r < 0 root exists if |beta| < theta_E
            r = np.array([b + tE, b - tE]) / (1.0 - kappa)
            r = r[[True, b < tE]]
            assert len(im) == len(r)
            xr, yr = cx + r * np.cos(phi), cy + r * np.sin(phi)
            d, j = _match(im.x, im.y, xr, yr)
            assert d < 1e-10
            # eigenvalues (1 - kappa) radial and 1 - kappa - theta_E / |theta| tangential
            mu = 1.0 / ((1.0 - kappa) * (1.0 - kappa - tE / np.abs(r[j])))
            np.testing.assert_allclose(im.magnification, mu, rtol=1e-10)
            _check_images(im, beta, (cx, cy))


def test_sis_shear_critical_curve_closed_form(rng):
    tE, g, pg, cx, cy = 1.3, 0.12, 0.4, 0.1, -0.2
    lens = SIS(tE, cx, cy) + Shear(g, pg)
    model, kw = LensModel(["SIS", "SHEAR"]), _kwargs(lens)[1]
    crit, caus = solve.critical_curves_and_caustics(lens)
    assert len(crit.tangential) == 1 and crit.radial == []  # radial: degenerate at the centre
    assert len(caus.tangential) == 1 and caus.radial == []
    pts = crit.tangential[0]
    np.testing.assert_array_equal(pts[0], pts[-1])
    dx, dy = pts[:, 0] - cx, pts[:, 1] - cy
    phi = np.arctan2(dy, dx)
    # det A = 1 - g² - (theta_E / r) (1 - g cos 2(phi - phi_g)) for SIS + shear
    r_exact = tE * (1.0 - g * np.cos(2.0 * (phi - pg))) / (1.0 - g**2)
    np.testing.assert_allclose(np.hypot(dx, dy), r_exact, rtol=1e-10)
    bx, by = model.ray_shooting(pts[:, 0], pts[:, 1], kw)
    np.testing.assert_allclose(caus.tangential[0], np.stack([bx, by], axis=1), atol=1e-12)
    # 4 images inside the caustic, 2 outside (the pseudo-caustic of an SIS + shear is large)
    lenseq = LensEquationSolver(model)
    for inside, n in ((True, 4), (False, 2)):
        beta = _sample_inside(rng, caus.tangential[0], inside=inside)
        im = solve.solve_lens_equation(lens, *beta)
        assert len(im) == n
        _check_images(im, beta, (cx, cy), (model, kw))
        xl, yl = lenseq.image_position_from_source(
            beta[0], beta[1], kw, solver="analytical", magnification_limit=BRIGHT
        )
        assert _match(im.x, im.y, xl, yl)[0] < 1e-6


def test_singular_centre_on_grid_node():
    # an SIS centred on a grid node: the autodiff Jacobian is 1 there and -inf around, a
    # discontinuity that marching squares sees as a tiny closed curve; it must be dropped
    crit = solve.critical_curves(SIS(1.0), extent=2.0, center=(0.0, 0.0), n_grid=101)
    assert crit.radial == [] and len(crit.tangential) == 1
    np.testing.assert_allclose(np.hypot(*crit.tangential[0].T), 1.0, rtol=1e-10)


# ---------------------------------------------------------------------------- EPL + shear


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # lenstronomy's EPL at its centre
def test_epl_shear_quads_and_doubles_vs_lenstronomy(rng):
    mag = eqx.filter_jit(lensing.magnification)
    counts = []
    for _ in range(4):
        lens = _random_epl_shear(rng)
        caus = solve.caustics(lens)
        assert len(caus.tangential) == 1
        names, kw = _kwargs(lens)
        model = LensModel(names)
        lenseq = LensEquationSolver(model)
        for inside in (True, True, False):
            beta = _sample_inside(rng, caus.tangential[0], inside=inside)
            im = solve.solve_lens_equation(lens, *beta, min_magnification=BRIGHT)
            counts.append(len(im))
            assert len(im) == (4 if inside else 2)
            _check_images(im, beta, solve.lens_center(lens), (model, kw))
            # the solver's mu (1 / det of its Newton Jacobian) vs jaxcab.lensing (padded to
            # one shape, so compiled once)
            xs, ys = np.resize(im.x, 4), np.resize(im.y, 4)
            np.testing.assert_allclose(im.magnification, mag(lens, xs, ys)[: len(im)], rtol=1e-10)
            xl, yl = lenseq.image_position_from_source(
                beta[0], beta[1], kw, solver="analytical", magnification_limit=BRIGHT
            )
            assert _match(im.x, im.y, xl, yl)[0] < 1e-6
    assert counts.count(4) == 8 and counts.count(2) == 4


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_fold_pair_found_by_refinement():
    # a source just inside a fold: two images closer than the coarse grid spacing
    lens = EPL(1.2, 1.0, 0.7, 0.3) + Shear(0.06, 1.1)
    caus = solve.caustics(lens).tangential[0]
    names, kw = _kwargs(lens)
    model = LensModel(names)
    # the fold point nearest the centre of the caustic, moved inwards by 1e-5 theta_E
    mid = caus[:-1].mean(axis=0)
    k = np.argmin(np.hypot(*(caus[:-1] - mid).T))
    beta = caus[k] + 1.2e-5 * (mid - caus[k]) / np.hypot(*(mid - caus[k]))
    assert solve.point_in_caustic(caus, *beta)
    xl, yl = LensEquationSolver(model).image_position_from_source(
        beta[0], beta[1], kw, solver="analytical", magnification_limit=BRIGHT
    )
    assert len(xl) == 4
    sep = np.hypot(xl[:, None] - xl, yl[:, None] - yl)
    h = 2 * (3 * 1.2 + np.hypot(*beta)) / 199  # default coarse grid spacing
    assert sep[sep > 0].min() < 0.5 * h
    im = solve.solve_lens_equation(lens, *beta, min_magnification=BRIGHT)
    assert len(im) == 4
    assert _match(im.x, im.y, xl, yl)[0] < 1e-6
    _check_images(im, beta, solve.lens_center(lens), (model, kw))


def test_epl_shear_multipole_vs_lenstronomy_grid_solver():
    lens = (
        EPL(1.4, 1.05, 0.75, 0.0, 0.05, -0.03)
        + Shear(0.07, 0.5)
        + EllipticalMultipole(
            m=4, a_m=0.01, phi_m=0.2, q=0.75, phi=0.0, theta_E=1.4, center_x=0.05, center_y=-0.03
        )
    )
    beta = (0.07, -0.05)  # near the centre of the caustic (~0.2" across)
    names, kw = _kwargs(lens)
    model = LensModel(names)
    im = solve.solve_lens_equation(lens, *beta, min_magnification=BRIGHT)
    assert len(im) == 4
    _check_images(im, beta, solve.lens_center(lens), (model, kw))
    xl, yl = LensEquationSolver(model).image_position_from_source(
        beta[0],
        beta[1],
        kw,
        min_distance=0.02,
        search_window=4.0,
        precision_limit=1e-12,
        num_iter_max=200,
        magnification_limit=BRIGHT,
    )
    assert _match(im.x, im.y, xl, yl)[0] < 1e-6


def test_epl_shear_critical_curves_vs_lenstronomy(rng):
    # t = 0.8 has a radial critical curve (radius ~0.13 theta_E), t >= 1 has none
    lenses = [_random_epl_shear(rng), EPL(1.5, 0.8, 0.8, 0.3) + Shear(0.05, 1.0)]
    assert float(lenses[0].components[0].t) != 1.0
    for lens in lenses:
        crit, caus = solve.critical_curves_and_caustics(lens)
        names, kw = _kwargs(lens)
        model = LensModel(names)
        t, tE = float(lens.components[0].t), float(lens.components[0].theta_E)
        assert len(crit.tangential) == 1
        # radial curve: none for t >= 1; radius ~ theta_E (1 - t)^(1/t) for t < 1, found if
        # several grid cells (2 * 2.5 theta_E / 255) across
        if t >= 1.0:
            assert crit.radial == []
        elif (1.0 - t) ** (1.0 / t) > 3 * 5.0 / 255:
            assert len(crit.radial) == 1
        for kind in ("tangential", "radial"):
            for pts, cpts in zip(getattr(crit, kind), getattr(caus, kind), strict=True):
                f_xx, f_xy, f_yx, f_yy = model.hessian(pts[:, 0], pts[:, 1], kw)
                det = (1 - f_xx) * (1 - f_yy) - f_xy * f_yx
                assert np.abs(det).max() < 1e-8
                kappa = 0.5 * (f_xx + f_yy)
                gamma = np.hypot(0.5 * (f_xx - f_yy), f_xy)
                lam_t, lam_r = 1 - kappa - gamma, 1 - kappa + gamma
                lam, other = (lam_t, lam_r) if kind == "tangential" else (lam_r, lam_t)
                assert np.abs(lam).max() < 1e-8 and np.abs(other).min() > 1e-2
                bx, by = model.ray_shooting(pts[:, 0], pts[:, 1], kw)
                np.testing.assert_allclose(cpts, np.stack([bx, by], 1), atol=1e-10)
        # lenstronomy: contours of 1/mu on a 0.02" grid; the tangential curve is the largest
        c = solve.lens_center(lens)
        ra, dec, ra_c, dec_c = LensModelExtensions(model).critical_curve_caustics(
            kw,
            compute_window=6.0 * tE,
            grid_scale=0.02,
            center_x=c[0],
            center_y=c[1],
        )
        areas = [_area(np.stack([a, b], 1)) for a, b in zip(ra, dec, strict=True)]
        k = int(np.argmax(areas))
        np.testing.assert_allclose(_area(crit.tangential[0]), areas[k], rtol=2e-3)
        ref_caustic = _area(np.stack([ra_c[k], dec_c[k]], 1))
        np.testing.assert_allclose(_area(caus.tangential[0]), ref_caustic, rtol=3e-2)


# ---------------------------------------------------------------------------- API


def test_point_in_caustic():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    bx = np.array([0.5, 1.5, 0.01, -0.01, 0.99])
    by = np.array([0.5, 0.5, 0.99, 0.5, 0.01])
    expected = [True, False, True, False, True]
    np.testing.assert_array_equal(solve.point_in_caustic(square, bx, by), expected)
    closed = np.vstack([square, square[:1]])
    np.testing.assert_array_equal(solve.point_in_caustic(closed, bx, by), expected)
    # a clockwise circle traversed twice: winding -2, still inside
    a = -np.linspace(0, 4 * np.pi, 400, endpoint=False)
    twice = np.stack([np.cos(a), np.sin(a)], 1)
    np.testing.assert_array_equal(solve.point_in_caustic(twice, [0.3, 1.2], 0.0), [True, False])
    jitted = jax.jit(solve.point_in_caustic)(jnp.asarray(square), bx, by)
    np.testing.assert_array_equal(jitted, expected)
    with pytest.raises(ValueError, match="curve"):
        solve.point_in_caustic(square[:2], 0.0, 0.0)
    with pytest.raises(ValueError, match="curve"):
        solve.point_in_caustic(np.zeros((5, 3)), 0.0, 0.0)


def test_min_magnification_and_determinism():
    lens = EPL(1.3, 0.85, 0.7, 0.2) + Shear(0.05, 0.7)
    beta = (0.03, -0.02)
    a = solve.solve_lens_equation(lens, *beta)
    b = solve.solve_lens_equation(lens, *beta)
    for f in ("x", "y", "magnification", "parity", "residual"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    mu = np.sort(np.abs(a.magnification))
    threshold = 0.5 * (mu[-3] + mu[-2])  # between the 2nd and 3rd brightest
    bright = solve.solve_lens_equation(lens, *beta, min_magnification=threshold)
    assert len(bright) == 2
    keep = np.abs(a.magnification) >= threshold
    np.testing.assert_array_equal(bright.x, a.x[keep])
    np.testing.assert_array_equal(bright.magnification, a.magnification[keep])
    # any faint image of this shallow EPL (t < 1) is the central one, a maximum
    faint = np.abs(a.magnification) < BRIGHT
    assert len(a) - faint.sum() == 4
    assert np.all(np.hypot(a.x[faint], a.y[faint]) < 0.01) and np.all(a.parity[faint] == 1)


def test_no_recompile_for_new_lens_of_same_structure(rng):
    lens1, lens2 = _random_epl_shear(rng), _random_epl_shear(rng)
    solve.solve_lens_equation(lens1, 0.01, 0.02)
    solve.critical_curves(lens1)
    sizes = (
        solve._solve_kernel._cached._cache_size(),
        solve._det_grid._cached._cache_size(),
        solve._refine_critical._cached._cache_size(),
    )
    solve.solve_lens_equation(lens2, 0.05, -0.01, search_radius=4.0)
    solve.critical_curves(lens2, extent=4.0)
    assert sizes == (
        solve._solve_kernel._cached._cache_size(),
        solve._det_grid._cached._cache_size(),
        solve._refine_critical._cached._cache_size(),
    )


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(search_radius=0.0), "search_radius"),
        (dict(search_radius=np.nan), "search_radius"),
        (dict(n_grid=2), "n_grid"),
        (dict(n_grid=50.5), "n_grid"),
        (dict(n_refine=0), "n_refine"),
        (dict(tol=-1.0), "tol"),
        (dict(min_magnification=-1.0), "min_magnification"),
        (dict(center=(0.0,)), "center"),
        (dict(merge_radius=0.0), "merge_radius"),
    ],
)
def test_bad_input_solver(kwargs, match):
    with pytest.raises(ValueError, match=match):
        solve.solve_lens_equation(SIS(1.0), 0.1, 0.0, **kwargs)


def test_bad_input_curves():
    with pytest.raises(ValueError, match="beta"):
        solve.solve_lens_equation(SIS(1.0), np.nan, 0.0)
    with pytest.raises(ValueError, match="extent"):
        solve.critical_curves(SIS(1.0), extent=-1.0)
    with pytest.raises(ValueError, match="n_grid"):
        solve.caustics(SIS(1.0), n_grid=1)
