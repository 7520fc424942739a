"""The minimiser's own iteration loop (a traced step budget) takes optimistix's steps, and the
multi-start screen (``BFGSOptions.screen_steps``) keeps the best starts running and says which
it stopped."""

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import fit_macromodel
from jaxcab.fit.optimise import BFGSOptions, _solve


def _rosenbrock(y, args):
    a, b = args
    return jnp.sum(b * (y[1:] - y[:-1] ** 2) ** 2 + (a - y[:-1]) ** 2)


def _residuals(y, args):
    a, b = args
    return jnp.concatenate([jnp.sqrt(b) * (y[1:] - y[:-1] ** 2), a - y[:-1]])


Y0 = jnp.array([-1.2, 1.0, -0.5, 0.8])
ARGS = (jnp.asarray(1.0), jnp.asarray(10.0))


@pytest.mark.parametrize("max_steps", [3, 200])
def test_the_loop_takes_optimistix_steps(max_steps):
    solver = optx.BFGS(rtol=1e-8, atol=1e-8)
    want = optx.minimise(_rosenbrock, solver, Y0, ARGS, max_steps=max_steps, throw=False)
    y, state, result, n = jax.jit(lambda b: _solve(_rosenbrock, solver, Y0, ARGS, b))(
        max_steps)
    np.testing.assert_array_equal(np.asarray(y), np.asarray(want.value))
    assert int(n) == int(want.stats["num_steps"])
    assert result == want.result
    np.testing.assert_array_equal(np.asarray(state.f_info.grad),
                                  np.asarray(want.state.f_info.grad))
    if max_steps == 3:
        assert result == optx.RESULTS.nonlinear_max_steps_reached
    else:
        assert result == optx.RESULTS.successful and int(n) < max_steps


def test_the_loop_takes_levenberg_marquardt_steps():
    solver = optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10)
    want = optx.least_squares(_residuals, solver, Y0, ARGS, max_steps=100, throw=False)
    y, _, result, n = _solve(_residuals, solver, Y0, ARGS, 100)
    np.testing.assert_array_equal(np.asarray(y), np.asarray(want.value))
    assert int(n) == int(want.stats["num_steps"]) and result == want.result


def test_the_gradient_stop_ends_early_and_successfully():
    solver = optx.BFGS(rtol=1e-12, atol=1e-12)
    _, _, _, n_full = _solve(_rosenbrock, solver, Y0, ARGS, 500)
    y, state, result, n = _solve(
        _rosenbrock, solver, Y0, ARGS, 500,
        stop_fn=lambda st: jnp.sqrt(jnp.sum(st.f_info.grad ** 2)) <= 1e-3)
    assert result == optx.RESULTS.successful and 0 < int(n) < int(n_full)
    g = jax.grad(_rosenbrock)(y, ARGS)
    assert float(jnp.sqrt(jnp.sum(g ** 2))) <= 1e-3
    np.testing.assert_allclose(np.asarray(state.f_info.grad), np.asarray(g), atol=1e-12)
    with pytest.raises(ValueError, match="gstop"):
        BFGSOptions(gstop=-1.0)


def test_a_zero_budget_leaves_the_start():
    y, _, result, n = _solve(_rosenbrock, optx.BFGS(rtol=1e-8, atol=1e-8), Y0, ARGS, 0)
    np.testing.assert_array_equal(np.asarray(y), np.asarray(Y0))
    assert int(n) == 0 and result == optx.RESULTS.successful


def test_screen_options_are_checked():
    for bad in (dict(screen_steps=0), dict(screen_steps=2.5), dict(keep=0)):
        with pytest.raises(ValueError, match="screen_steps|keep"):
            BFGSOptions(**bad)


def test_the_screen_keeps_the_best_starts_and_flags_the_rest(mock):
    """Four starts, a 5-step screen, keep 1: per start either still running and among the
    kept (one), stopped by its own test within the screen, or screened out (flagged, not
    converged, 5 steps); the kept one runs on to the unscreened fit's optimum."""
    kw = dict(init="truth", n_starts=4, polish=False, max_steps=300, lens_light=None)
    full = fit_macromodel(mock, **kw)
    r = fit_macromodel(mock, solver=BFGSOptions(max_steps=300, screen_steps=5, keep=1), **kw)
    screened = r.search.get("screened")
    assert screened is not None and screened.shape == (4,)
    assert 1 <= screened.sum() <= 3
    assert not np.any(r.start_converged[screened])
    np.testing.assert_array_equal(r.start_steps[screened], 5)
    assert r.converged and r.loss <= full.loss + 1e-3


def test_warm_start_fits_the_first_realisation_alike_and_the_rest_from_it(mock):
    """``warm_start``: realisation 0 is fitted as the cold fit, then every realisation
    starts from its optimum with the preconditioner recomputed there; they end no higher
    than the cold fits (on this mock one cold fit stops in a local optimum 2 above the warm
    one; steps are not always fewer: the optima of two realisations can lie far apart
    along the CAB's flat valleys)."""
    from jaxcab.fit import fit_cab

    kw = dict(max_steps=300, lens_light=None)
    cold = fit_cab(mock, 3, "truth", 0, **kw)
    warm = fit_cab(mock, 3, "truth", 0, warm_start=True, **kw)
    assert warm.steps[0, 0] >= cold.steps[0, 0]
    assert cold.converged.all() and warm.converged.all()
    assert np.all(warm.losses <= cold.losses + 1e-3)
    same = np.abs(warm.losses[:, 0] - cold.losses[:, 0]) < 1e-3
    assert same.sum() >= 2
    np.testing.assert_allclose(warm.per_realization[same], cold.per_realization[same],
                               atol=1e-3)
    with pytest.raises(TypeError, match="warm_start"):
        BFGSOptions(warm_start=1)


def _opt(loss: float, converged: bool):
    from jaxcab.fit.optimise import Optimisation

    one = np.zeros((1, 1))
    return Optimisation(u=np.zeros((1, 1, 2)), loss=np.full((1, 1), loss),
                        converged=np.full((1, 1), converged), num_steps=one, best=np.zeros(1, int),
                        u_starts=np.zeros((1, 2)), loss_start=0.0, compile_s=0.0, run_s=0.0,
                        whiten=(np.eye(2), np.eye(2)))


def test_the_polish_replaces_the_starts_only_when_it_is_better():
    """A roundoff-level lower loss of an unconverged polish (seen on the full-size pipeline
    mock: 5e-11 lower after 500 steps at the optimum) does not replace a converged fit."""
    from jaxcab.fit.macro import LOSS_TIE, _better

    assert not _better(_opt(100.0 - 5e-11, False), _opt(100.0, True))
    assert _better(_opt(100.0 - 10 * LOSS_TIE, False), _opt(100.0, True))
    assert _better(_opt(100.0 + 1e-9, True), _opt(100.0, False))
    assert not _better(_opt(100.0 + 1e-9, True), _opt(100.0, True))
    assert not _better(_opt(np.inf, True), _opt(100.0, False))
    assert _better(_opt(100.0, False), _opt(np.nan, False))


def test_the_fit_programs_loss_and_hessian_equal_value_and_grads(mock):
    """``evaluate`` / ``evaluated_hessian`` (the minimiser's program given no steps, on the
    first of 2 realisations x 2 starts) give ``value_and_grad``'s loss, gradient and FD
    Hessian."""
    from jaxcab.fit._init import cab_init
    from jaxcab.fit._inputs import fit_inputs
    from jaxcab.fit.optimise import (
        evaluate,
        evaluated_hessian,
        fd_hessian,
        loss_function,
        value_and_grad,
    )

    images = np.asarray(mock.noise_realizations(2, jax.random.PRNGKey(4)))
    inp = fit_inputs(mock, images=images)
    setup, p0 = cab_init(mock, "truth", None)
    u = np.asarray(setup.space.to_unconstrained(p0))
    objective = loss_function(setup, inp.problem, u_ref=u + 0.1)
    first = fit_inputs(mock, images=images[0]).data
    points = u + 0.01 * np.random.default_rng(0).normal(size=(5, u.size))
    loss, grad = evaluate(objective, points, inp.data, n_starts=2)
    for p, l1, g1 in zip(points, loss, grad, strict=True):
        l0, g0 = value_and_grad(objective, jnp.asarray(p), first)
        np.testing.assert_allclose(l1, float(l0), rtol=1e-12)
        np.testing.assert_allclose(g1, np.asarray(g0), rtol=1e-9, atol=1e-9)
    l_fd, h_fd = fd_hessian(objective, first, u)
    l_ev, h_ev = evaluated_hessian(objective, inp.data, u, n_starts=2)
    assert l_ev == pytest.approx(l_fd, rel=1e-12)
    np.testing.assert_allclose(h_ev, h_fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(h_fd)))
