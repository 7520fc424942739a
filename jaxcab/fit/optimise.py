"""Gradient optimisation of a fit set-up: BFGS (optimistix), multi-start, over starts and
noise realisations in one compiled call (a ``jax.lax.map`` over the (realisation, start)
pairs, ``batch_size`` of them vmapped together: :func:`default_batch_size`).

The loss, optimistix style ``fn(z, args)``: ``-log L`` (imaging, plus the image-position term
when given) plus a weak Gaussian prior ``|u - u_ref|² / (2 w²)`` on the unconstrained
parameters ``u`` (``w = prior_width``, default 10 unconstrained units: it only keeps exactly
flat directions, such as the CAB's mass-sheet-like rescaling of all stretches with the source
size, from drifting; it does not move a constrained optimum measurably).

Preconditioning. BFGS starts from an identity Hessian, and the parameters differ in scale by
orders of magnitude (a quasar position is fixed to ~1e-4", a Sérsic index to ~1e-1). The
optimiser therefore works in whitened coordinates ``z``, ``u = u_c + T z`` with
``T = V diag(1/sqrt(w_i))`` from the eigen-decomposition ``H = V diag(w) V^T`` of the loss
Hessian at the initial guess ``u_c`` (on one data set, shared by all realisations; ``|w|``
floored at ``1e-10 max|w|`` and ``1 / prior_width²``; by central differences of the
gradient, evaluated by the fit's own compiled program: :func:`evaluated_hessian`). One unit
of ``z`` is then about one
standard deviation, so BFGS's step control and ``atol`` are in units of sigma.

Multi-start (:func:`make_starts`): start 0 is the guess; the others move the source scale
parameters (shapelet ``beta`` and Sérsic ``R``, the known multimodality of the Sérsic +
shapelets likelihood) over a log grid spanning ``scale_range`` and add a Gaussian
jitter of ``jitter`` sigma (whitened units) to every parameter. The best finite final loss
wins (per realisation).

The loss is an :class:`Objective` (set-up, problem, image positions, weak prior), the solver
a :class:`BFGSOptions` (tolerances, steps, the convergence test, the loop's batch size) or a
:class:`LeastSquaresOptions` (Levenberg-Marquardt, dogleg or Gauss-Newton on the residual
vector :meth:`Objective.residuals`, same fields).

Convergence: optimistix's solver steps in a loop of this module (:func:`_solve`, step for
step ``optx.minimise(..., throw=False)``) whose step limit is a traced per-fit budget, so one
compiled call serves the first run, the screen, the restarts and the warm start, and a fit
given no steps costs one evaluation. A fit is ``converged`` iff its optimistix
result is ``RESULTS.successful`` (a run stopped by ``max_steps`` or a failed line search is
not), its final loss is finite, and the norm of its whitened gradient at the end
(``grad_norm``, recorded for every fit) is at most ``gtol``. optimistix's BFGS stops on a
Cauchy test of the step and the loss change, not on the gradient, and can stop on a slope
when its inverse-Hessian estimate is poor; a fit that stopped "successfully" with a large
gradient is restarted (``restarts`` times, a fresh BFGS from where it stopped, the same
compiled call). Nothing is dropped or hidden: every start and realisation keeps its loss,
steps, gradient norm and flag; starts stopped by the screen (``BFGSOptions.screen_steps``)
are flagged in ``Optimisation.screened``.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import collections
import dataclasses
import time
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float

from jaxcab._checks import is_int
from jaxcab.likelihood.imaging import log_likelihood
from jaxcab.likelihood.positions import ImagePositions, image_position_residuals
from jaxcab.likelihood.problem import CutoutData, CutoutProblem
from jaxcab.vocabulary import LEAST_SQUARES_SOLVERS, SOLVERS

#: parameters spread by the multi-start (the source scales: the Sérsic + shapelets
#: likelihood has several maxima in them)
SOURCE_SCALES = ("beta_shapelets", "R_sersic")


#: the default width of the weak prior on the unconstrained parameters (module docstring)
DEFAULT_PRIOR_WIDTH = 10.0
#: the default largest whitened gradient norm of a converged fit (module docstring)
DEFAULT_GTOL = 0.1
#: the default whitened gradient norm below which BFGS stops (BFGSOptions.gstop): there
#: the loss is within ~gstop² / (2 lambda_min) of a quadratic optimum, lambda_min the
#: smallest whitened Hessian eigenvalue at the end (~1 near the start's curvature; down to
#: ~1e-6 in the flattest certified CAB fits, results §15: 5e-7), below the loss change the
#: Cauchy test already accepts (atol + rtol |loss| ~ 1e-5)
DEFAULT_GSTOP = 1e-6


class Objective(eqx.Module):
    """The loss of a fit set-up, optimistix style: ``objective(u, data)`` = ``-log L``
    (imaging, plus the image-position term with ``positions``) + a weak Gaussian prior
    ``|u - u_ref|² / (2 prior_width²)`` + the set-up's gauge and prior penalty, for unconstrained
    parameters ``u`` (n,) and one (non-batched) :class:`CutoutData`."""

    setup: eqx.Module
    problem: CutoutProblem
    positions: ImagePositions | None
    u_ref: Float[Array, " n"] = eqx.field(converter=lambda v: jnp.asarray(v, jnp.float64))
    prior_width: float = eqx.field(static=True, default=DEFAULT_PRIOR_WIDTH)

    def __call__(self, u: Float[Array, " n"], data: CutoutData):
        params = self.setup.space.to_constrained(u)
        lens, src, ps = self.setup.build(params)
        res = log_likelihood(self.problem, data, lens, src, ps, positions=self.positions)
        prior = 0.5 * jnp.sum(((u - self.u_ref) / self.prior_width) ** 2) \
            + self.setup.penalty(u, self.u_ref, params)
        return -res.log_likelihood + prior

    def residuals(self, u: Float[Array, " n"], data: CutoutData) -> Float[Array, " m"]:
        """The loss as a sum of squares, ``loss = 0.5 * sum(residuals²)``: the normalised
        pixel residuals, the image-position residuals (with ``positions``), the weak prior's
        ``(u - u_ref) / prior_width`` and the set-up's gauge and prior residuals (what the
        least-squares solvers of :class:`LeastSquaresOptions` work on)."""
        params = self.setup.space.to_constrained(u)
        lens, src, ps = self.setup.build(params)
        res = log_likelihood(self.problem, data, lens, src, ps)
        parts = [res.residuals.ravel(), (u - self.u_ref) / self.prior_width,
                 self.setup.penalty_residuals(u, self.u_ref, params)]
        if self.positions is not None:
            parts.append(image_position_residuals(lens, ps, self.positions))
        return jnp.concatenate(parts)


def loss_function(model, problem: CutoutProblem, *, positions: ImagePositions | None = None,
                  prior_width: float = DEFAULT_PRIOR_WIDTH, u_ref=None) -> Objective:
    """The :class:`Objective` of ``model`` (``u_ref`` default zeros): ``fn(u, data)``."""
    u_ref = jnp.zeros(model.space.size) if u_ref is None else u_ref
    return Objective(model, problem, positions, u_ref, prior_width)


@eqx.filter_jit
def value_and_grad(objective: Objective, u, data: CutoutData):
    """``(loss, gradient)`` of ``objective`` at ``u`` (compiled once per structure)."""
    return jax.value_and_grad(objective)(u, data)


@eqx.filter_jit
def hessian_vector_product(objective: Objective, u, v, data: CutoutData):
    """``H(u) v`` (n,) of ``objective``'s loss, forward over reverse mode (compiled once per
    structure): exact where central differences of the gradient drown in its round-off."""
    return jax.jvp(lambda w: jax.grad(objective)(w, data), (u,), (v,))[1]


def _fd_points(u, step: float) -> np.ndarray:
    """``(2 n, n)``: ``u + step e_i`` then ``u - step e_i`` (the central differences'
    points)."""
    u = np.asarray(u, dtype=float)
    eye = step * np.eye(u.size)
    return np.concatenate([u + eye, u - eye])


def _fd_from_gradients(grads, step: float) -> np.ndarray:
    """The symmetrised central-difference Hessian from the gradients ``(2 n, n)`` at
    :func:`_fd_points`."""
    grads = np.asarray(grads, dtype=float)
    n = grads.shape[1]
    hess = (grads[:n] - grads[n:]) / (2.0 * step)
    return 0.5 * (hess + hess.T)


def fd_hessian_of(grad_fn, u, step: float = 1e-4) -> np.ndarray:
    """Symmetrised Hessian of a function by central differences of its (compiled) gradient
    ``grad_fn(u) -> (n,)``: 2 n gradient calls."""
    return _fd_from_gradients([np.asarray(grad_fn(jnp.asarray(p)))
                               for p in _fd_points(u, step)], step)


def fd_hessian(objective: Objective, data: CutoutData, u,
               step: float = 1e-4) -> tuple[float, np.ndarray]:
    """``(loss(u), Hessian)`` of ``objective`` on one data set by central differences of its
    compiled gradient (:func:`fd_hessian_of`; compiling ``jax.hessian`` of the likelihood
    costs ~50 s on 2 cores, the gradient, which the optimiser needs anyway, ~15 s)."""
    loss0, _ = value_and_grad(objective, jnp.asarray(u, jnp.float64), data)

    def grad_fn(v):
        return value_and_grad(objective, v, data)[1]

    return float(loss0), fd_hessian_of(grad_fn, u, step)


def whitening(hess: Float[Array, "n n"], prior_width: float) -> tuple[np.ndarray, np.ndarray]:
    """``(T, T_inv)`` with ``T T^T ~ H^-1`` (see the module docstring); numpy arrays."""
    h = np.asarray(hess, dtype=float)
    if not np.all(np.isfinite(h)):
        raise ValueError("the loss Hessian at the initial guess is not finite: check the guess")
    w, v = np.linalg.eigh(0.5 * (h + h.T))
    w = np.maximum(np.abs(w), max(1e-10 * np.max(np.abs(w)), 1.0 / prior_width**2))
    return v / np.sqrt(w)[None, :], np.sqrt(w)[:, None] * v.T


class _Batch(eqx.Module):
    """The minimiser's output, arrays of shape (n_real, n_starts, ...)."""

    u: Array
    z: Array
    loss: Array
    success: Array
    grad_norm: Array
    num_steps: Array
    budget_hit: Array
    grad: Array


#: how many times the batched minimiser has been traced (= compiled), per model class: a fit
#: of another lens with the same shapes (sign pattern, cutout placement, ...) adds none
TRACE_COUNT: collections.Counter = collections.Counter()


#: optimistix solvers by :attr:`BFGSOptions.method` / :attr:`LeastSquaresOptions.method`
_SOLVERS = dict(zip(SOLVERS, (optx.BFGS, optx.LevenbergMarquardt, optx.Dogleg,
                              optx.GaussNewton), strict=True))


def _solve(fn, solver, y0: Float[Array, " n"], args, budget, options=None, stop_fn=None):
    """``(y, state, result, num_steps)``: optimistix's iteration of ``solver`` on ``fn(y,
    args)`` (a scalar loss for a minimiser, a residual vector for a least-squares solver)
    from ``y0``, step for step that of ``optx.minimise`` / ``optx.least_squares`` with
    ``throw=False`` (forward only: no adjoint), but with the step limit ``budget`` a traced
    integer: one compiled loop serves every budget, and a budget of 0 returns the start
    (``result`` successful, ``num_steps`` 0). Stopped by the budget:
    ``RESULTS.nonlinear_max_steps_reached``. ``stop_fn(state)``: an extra stopping test
    after each step (``result`` stays successful)."""
    def fn_aux(y, a):
        return fn(y, a), None

    options = {} if options is None else options
    tags = frozenset()
    f_struct = jax.eval_shape(fn, y0, args)
    state = solver.init(fn_aux, y0, args, options, f_struct, None, tags)

    def terminate(y, st):
        stop, result = solver.terminate(fn_aux, y, args, options, st, tags)
        return stop, optx.RESULTS.where(jnp.all(jnp.isfinite(y)), result,
                                        optx.RESULTS.nonfinite)

    stop0, result0 = terminate(y0, state)
    dynamic0, static = eqx.partition(state, eqx.is_array)

    def cond(carry):
        _, n, _, stop, result = carry
        return ~stop & (result == optx.RESULTS.successful) & (n < budget)

    def body(carry):
        y, n, dynamic, _, _ = carry
        new_y, new_state, _ = solver.step(fn_aux, y, args, options,
                                          eqx.combine(static, dynamic), tags)
        stop, result = terminate(y, new_state)  # optimistix tests the step's start point
        if stop_fn is not None:
            stop = stop | stop_fn(new_state)
        return new_y, n + 1, eqx.partition(new_state, eqx.is_array)[0], stop, result

    y, n, dynamic, stop, result = jax.lax.while_loop(
        cond, body, (y0, jnp.asarray(0), dynamic0, stop0, result0))
    hit = (result == optx.RESULTS.successful) & ~stop & (n >= budget) & (budget > 0)
    result = optx.RESULTS.where(hit, optx.RESULTS.nonlinear_max_steps_reached, result)
    return y, eqx.combine(static, dynamic), result, n


@eqx.filter_jit
def _minimise_batch(objective: Objective, u_c, t_mat, z0, budget, d, var, fixed, noise, rtol,
                    atol, gstop, batch_size: int, method: str = "bfgs"):
    """``method`` (BFGS on the loss, or a least-squares solver on the residuals) of every
    (realisation, start) pair: ``z0`` (n_real * n_starts, n) whitened starts,
    realisation-major, ``budget`` (n_real * n_starts,) their step limits (traced: 0 leaves a
    fit where it is); ``d``, ``var``, ``fixed`` the batched data arrays."""
    TRACE_COUNT[type(objective.setup).__name__] += 1

    def fn(z, args):
        d1, v1, f1 = args
        return objective(u_c + t_mat @ z, CutoutData(d1, v1, noise, f1))

    def fn_residuals(z, args):
        d1, v1, f1 = args
        return objective.residuals(u_c + t_mat @ z, CutoutData(d1, v1, noise, f1))

    solver = _SOLVERS[method](rtol=rtol, atol=atol)

    def one(z_start, steps, d1, v1, f1):
        args = (d1, v1, f1)
        if method == "bfgs":
            # stopped also where the gradient (at the accepted point, whitened) is below
            # gstop: the Cauchy test can crawl on along a flat valley at the optimum
            z, state, result, n = _solve(
                fn, solver, z_start, args, steps,
                stop_fn=lambda st: jnp.sqrt(jnp.sum(st.f_info.grad ** 2)) <= gstop)
            # the gradient at the last accepted point (the solver's own: no extra
            # evaluation), unless the fit did not move (budget 0: no gradient evaluated)
            loss, grad = jax.lax.cond(n > 0, lambda: (fn(z, args), state.f_info.grad),
                                      lambda: jax.value_and_grad(fn)(z, args))
        else:
            z, _, result, n = _solve(fn_residuals, solver, z_start, args, steps)
            loss, grad = jax.value_and_grad(fn)(z, args)
        ok = (result == optx.RESULTS.successful) & jnp.isfinite(loss)
        g = jnp.sqrt(jnp.sum(grad ** 2))
        hit = result == optx.RESULTS.nonlinear_max_steps_reached
        return _Batch(u_c + t_mat @ z, z, loss, ok, g, n, hit, grad)

    n_real = d.shape[0]
    n_starts = z0.shape[0] // n_real

    def member(i):  # fit i of the flattened (realisation, start) grid
        r = i // n_starts
        return one(z0[i], budget[i], d[r], var[r], None if fixed is None else fixed[r])

    out = jax.lax.map(member, jnp.arange(n_real * n_starts), batch_size=batch_size)
    return jax.tree.map(lambda a: a.reshape(n_real, n_starts, *a.shape[1:]), out)


def default_batch_size() -> int:
    """Fits run together (vmapped) per iteration of the loop over (realisation, start) pairs
    by default: 1 on CPU (a vmapped BFGS while loop runs every member until the slowest has
    stopped), all at once (0) on an accelerator, where the batch is what fills the device."""
    return 1 if jax.default_backend() == "cpu" else 0


@dataclasses.dataclass(frozen=True)
class BFGSOptions:
    """The solver configuration of :func:`minimise`: ``rtol`` (relative) and ``atol`` (sigma
    units of the whitened coordinates) of optimistix's Cauchy test on the step and the loss
    change; ``max_steps``; ``gtol``: the largest whitened gradient norm of a converged fit;
    ``restarts``: fresh runs of a fit that stopped with a larger gradient (module
    docstring); ``polish``: a :class:`LeastSquaresOptions` run from where the fits that still
    have a larger gradient stopped (None: none); ``batch_size``: how many of the
    ``n_real x n_starts`` fits advance together (vmapped) in the compiled loop over them
    (``jax.lax.map``), 0 all at once, None :func:`default_batch_size` (1 on CPU, 0 on an
    accelerator). ``screen_steps``: with more than ``keep`` starts, every fit first runs
    this many steps, then only the ``keep`` lowest losses of each realisation that are still
    running go on (a fresh solver from where they are, to ``max_steps`` in all); the others
    stay where the screen left them, not converged (``Optimisation.screened``). None (the
    default): every start runs to ``max_steps``. ``warm_start``: with several realisations,
    the fits of the first run first, the preconditioner is recomputed at their best, and
    every realisation (the first again) starts from where the first's fits ended: each then
    only moves by its noise (``num_steps`` counts both runs for the first; ``whiten`` is the
    new preconditioner); False (default): every realisation from the starts. ``gstop``: BFGS
    also stops (successfully) where the whitened gradient norm is at most this (0: only
    optimistix's Cauchy test, which can crawl on for hundreds of steps at an optimum with a
    flat direction)."""

    rtol: float = 1e-8
    atol: float = 1e-5
    max_steps: int = 500
    gtol: float = DEFAULT_GTOL
    restarts: int = 1
    batch_size: int | None = None
    polish: LeastSquaresOptions | None = None
    screen_steps: int | None = None
    keep: int = 2
    warm_start: bool = False
    gstop: float = DEFAULT_GSTOP

    #: the optimistix solver (:data:`_SOLVERS`)
    method = "bfgs"

    def __post_init__(self):
        if not is_int(self.max_steps) or self.max_steps < 1:
            raise ValueError(f"max_steps must be an integer >= 1, got {self.max_steps!r}")
        if self.batch_size is not None and (not is_int(self.batch_size) or self.batch_size < 0):
            raise ValueError(f"batch_size must be an integer >= 0 (0: all fits at once), got "
                             f"{self.batch_size!r}")
        if self.polish is not None and not isinstance(self.polish, LeastSquaresOptions):
            raise TypeError(f"polish must be None or a LeastSquaresOptions, got "
                            f"{type(self.polish).__name__}")
        if not is_int(self.restarts) or self.restarts < 0:
            raise ValueError(f"restarts must be an integer >= 0, got {self.restarts!r}")
        if self.screen_steps is not None and (not is_int(self.screen_steps)
                                              or self.screen_steps < 1):
            raise ValueError(f"screen_steps must be None or an integer >= 1, got "
                             f"{self.screen_steps!r}")
        if not isinstance(self.warm_start, bool):
            raise TypeError(f"warm_start must be True or False, got "
                            f"{type(self.warm_start).__name__}")
        if not is_int(self.keep) or self.keep < 1:
            raise ValueError(f"keep must be an integer >= 1, got {self.keep!r}")
        for name in ("rtol", "atol", "gtol", "gstop"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v >= 0:
                raise ValueError(f"{name} must be a number >= 0, got {v!r}")

    @property
    def loop_batch_size(self) -> int:
        """``batch_size`` with None resolved (a Python int: static in the compiled call)."""
        return default_batch_size() if self.batch_size is None else int(self.batch_size)


@dataclasses.dataclass(frozen=True)
class LeastSquaresOptions(BFGSOptions):
    """A Gauss-Newton-type solver on :meth:`Objective.residuals` instead of BFGS on the loss
    (the imaging chi² with solved amplitudes is a separable nonlinear least-squares problem):
    ``method`` ``"levenberg_marquardt"`` (default), ``"dogleg"`` or ``"gauss_newton"``
    (optimistix), in the same whitened coordinates; the other fields as
    :class:`BFGSOptions` (``rtol``, ``atol``: optimistix's Cauchy test). Each step costs one
    Jacobian (``n`` forward-mode passes) of the residual vector."""

    atol: float = 1e-8
    max_steps: int = 200
    method: str = "levenberg_marquardt"

    def __post_init__(self):
        super().__post_init__()
        if self.method not in LEAST_SQUARES_SOLVERS:
            raise ValueError(f"LeastSquaresOptions.method must be one of "
                             f"{list(LEAST_SQUARES_SOLVERS)}, got {self.method!r}")


@dataclasses.dataclass(frozen=True)
class Optimisation:
    """Raw result of :func:`minimise`: ``u`` (n_real, n_starts, n) unconstrained optima,
    ``loss``, ``converged``, ``num_steps`` (summed over restarts), ``grad_norm`` (the
    whitened gradient norm at the end) (n_real, n_starts); ``best`` (n_real,) index of the
    best start, ``u_starts`` (n_starts, n), ``loss_start`` (loss of the guess on the first
    data set), ``compile_s``, ``run_s`` (wall seconds; compile includes the Hessian's),
    ``whiten`` the preconditioner ``(T, T_inv)`` used (pass it back to repeat a fit),
    ``n_restarted`` how many fits were restarted, ``objective`` the loss minimised and
    ``gtol`` the solver's (for :func:`~jaxcab.fit.certify.certify`), ``n_polished`` how many
    fits the ``polish`` solver ran on (its run time is in ``run_s``, its compilation too),
    ``screened`` (n_real, n_starts) the fits the screen stopped (``BFGSOptions.screen_steps``;
    all False without one)."""

    u: np.ndarray
    loss: np.ndarray
    converged: np.ndarray
    num_steps: np.ndarray
    best: np.ndarray
    u_starts: np.ndarray
    loss_start: float
    compile_s: float
    run_s: float
    whiten: tuple[np.ndarray, np.ndarray]
    grad_norm: np.ndarray | None = None
    n_restarted: int = 0
    objective: Objective | None = None
    gtol: float = DEFAULT_GTOL
    n_polished: int = 0
    screened: np.ndarray | None = None

    @property
    def u_best(self) -> np.ndarray:
        return self.u[np.arange(self.u.shape[0]), self.best]

    @property
    def loss_best(self) -> np.ndarray:
        return self.loss[np.arange(self.loss.shape[0]), self.best]

    @property
    def converged_best(self) -> np.ndarray:
        return self.converged[np.arange(self.converged.shape[0]), self.best]

    @property
    def grad_norm_best(self) -> np.ndarray:
        return self.grad_norm[np.arange(self.grad_norm.shape[0]), self.best]


def max_steps_option(max_steps: int | None, minimise_options: dict, default: int) -> dict:
    """The ``max_steps`` keyword an entry point passes to :func:`minimise`: ``max_steps`` if
    given; else none when a ``solver`` object is given (its own ``max_steps`` holds); else
    ``default``."""
    if max_steps is not None:
        return {"max_steps": max_steps}
    return {} if minimise_options.get("solver") is not None else {"max_steps": default}


def solver_options(method: str = "bfgs", **fields) -> BFGSOptions:
    """The options object of a solver name (:data:`SOLVERS`) with ``fields``."""
    if method == "bfgs":
        return BFGSOptions(**fields)
    if method not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {method!r}")
    return LeastSquaresOptions(method=method, **fields)


def make_starts(space, u_guess, t_mat, n_starts: int, key, *, jitter: float = 1.0,
                scale_range: tuple[float, float] = (1 / 3, 3.0),
                scales: Sequence[str] = SOURCE_SCALES) -> np.ndarray:
    """``(n_starts, n)`` unconstrained starts (see the module docstring); start 0 = guess."""
    if n_starts < 1:
        raise ValueError(f"n_starts must be >= 1, got {n_starts}")
    u_guess = np.asarray(u_guess, dtype=float)
    starts = np.repeat(u_guess[None], n_starts, axis=0)
    if n_starts == 1:
        return starts
    k1, k2 = jax.random.split(key)
    noise = np.asarray(jax.random.normal(k1, (n_starts - 1, u_guess.size)))
    starts[1:] += jitter * noise @ np.asarray(t_mat).T
    sl = space.slices()
    logs = np.linspace(np.log(scale_range[0]), np.log(scale_range[1]), n_starts - 1)
    for i, name in enumerate(n for n in scales if n in sl):
        perm = np.asarray(jax.random.permutation(jax.random.fold_in(k2, i), n_starts - 1))
        starts[1:, sl[name]] += logs[perm][:, None]  # both are log-transformed scales
    return starts


def _as_batch(data: CutoutData):
    d, var, fixed = data.data, data.solve_variance, data.fixed_variance
    if not data.batched:
        d, var = d[None], var[None]
        fixed = None if fixed is None else fixed[None]
    return d, var, fixed


def _take(state, again: _Batch, pick):
    """``(u, z, loss, success, grad_norm, steps)`` with the fits ``pick`` (n_real, n_starts)
    replaced by those of the rerun ``again`` (steps added)."""
    u, z, loss, success, grad_norm, steps = state
    col = pick[..., None]
    return (np.where(col, again.u, u), np.where(col, again.z, z),
            np.where(pick, again.loss, loss), np.where(pick, again.success, success),
            np.where(pick, again.grad_norm, grad_norm),
            np.where(pick, steps + again.num_steps, steps))


def _solver_args(data: CutoutData, solver: BFGSOptions, first_only: bool = False) -> tuple:
    """The data and solver arguments of :func:`_minimise_batch` after the starts and budgets:
    the batched data (with ``first_only`` the first data set in every slot), the tolerances
    as arrays (traced: changing them does not recompile), the loop's batch size, the
    method."""
    d, var, fixed = _as_batch(data)
    if first_only:
        d, var = (np.broadcast_to(np.asarray(a[:1]), a.shape) for a in (d, var))
        fixed = None if fixed is None else np.broadcast_to(np.asarray(fixed[:1]), fixed.shape)
    return (d, var, fixed, data.noise, jnp.asarray(solver.rtol, jnp.float64),
            jnp.asarray(solver.atol, jnp.float64), jnp.asarray(solver.gstop, jnp.float64),
            solver.loop_batch_size, solver.method)


def evaluate(objective: Objective, points, data: CutoutData, *, n_starts: int = 1,
             solver: BFGSOptions | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(loss (m,), gradient (m, n))`` of ``objective`` at the unconstrained ``points``
    ``(m, n)`` on the first data set of ``data``, by the compiled program with which
    :func:`minimise` fits ``data``'s realisations x ``n_starts`` starts with ``solver``
    (default :class:`BFGSOptions`), given no steps: the evaluations and the fit compile once
    (a separate ``value_and_grad`` program costs as much again)."""
    solver = BFGSOptions() if solver is None else solver
    args = _solver_args(data, solver, first_only=True)
    k = args[0].shape[0] * n_starts
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    m, n = pts.shape
    pts = np.concatenate([pts, np.repeat(pts[:1], (-m) % k, axis=0)])
    head = (objective, jnp.zeros(n, jnp.float64), jnp.eye(n, dtype=jnp.float64))
    loss, grad = [], []
    for i in range(0, len(pts), k):
        out = _minimise_batch(*head, jnp.asarray(pts[i:i + k]), jnp.zeros(k, int), *args)
        loss.append(np.asarray(out.loss).ravel())
        grad.append(np.asarray(out.grad).reshape(k, n))
    return np.concatenate(loss)[:m], np.concatenate(grad)[:m]


def evaluated_hessian(objective: Objective, data: CutoutData, u, *, n_starts: int = 1,
                      solver: BFGSOptions | None = None,
                      step: float = 1e-4) -> tuple[float, np.ndarray]:
    """``(loss(u), Hessian)`` on the first data set by central differences (step ``step``)
    of the gradients of :func:`evaluate` (the fit's own compiled program; 2 n + 1 points)."""
    u = np.asarray(u, dtype=float)
    loss, grad = evaluate(objective, np.concatenate([u[None], _fd_points(u, step)]), data,
                          n_starts=n_starts, solver=solver)
    return float(loss[0]), _fd_from_gradients(grad[1:], step)


#: the option keywords of :func:`minimise` that are :class:`BFGSOptions` fields
SOLVER_FIELDS = tuple(f.name for f in dataclasses.fields(BFGSOptions))


def resolve_solver(solver: BFGSOptions | None = None, **fields) -> BFGSOptions:
    """The solver :func:`minimise` runs with ``solver=`` and the option keywords ``fields``:
    ``solver`` with ``fields`` replaced, or a :class:`BFGSOptions` of ``fields``."""
    if solver is None:
        return BFGSOptions(**fields)
    return dataclasses.replace(solver, **fields) if fields else solver


def minimise(model, problem: CutoutProblem, data: CutoutData, params0, *,
             positions: ImagePositions | None = None, n_starts: int = 1, key=None,
             jitter: float = 1.0, scale_range: tuple[float, float] = (1 / 3, 3.0),
             prior_width: float = DEFAULT_PRIOR_WIDTH, whiten=None, u_starts=None,
             u_ref=None, scales: Sequence[str] = SOURCE_SCALES,
             solver: BFGSOptions | None = None, **solver_options) -> Optimisation:
    """Minimise the :class:`Objective` of ``model`` from the guess ``params0`` (constrained,
    validated) on every realisation of ``data`` (batched or not) and every start, in one
    compiled call; returns an :class:`Optimisation`.

    ``solver``: a :class:`BFGSOptions` or :class:`LeastSquaresOptions`, or the fields of
    :class:`BFGSOptions` as keywords (``rtol``, ``atol``, ``max_steps``, ``gtol``,
    ``restarts``, ``batch_size``). ``whiten``: ``(T, T_inv)`` to
    reuse (e.g. the same preconditioner for separate fits); default from the Hessian at the
    guess on the first data set. ``u_starts``: explicit unconstrained starts
    ``(n_starts, n)`` (e.g. :func:`jaxcab.fit.global_search.spread_starts`) instead of
    :func:`make_starts` around the guess; the guess stays the preconditioner's centre.
    ``u_ref``: the centre of the weak prior (default the guess), ``prior_width`` its width.
    ``scales``: the parameters :func:`make_starts` spreads over ``scale_range``.
    """
    solver = resolve_solver(solver, **solver_options)
    if not is_int(n_starts) or n_starts < 1:
        raise ValueError(f"n_starts must be an integer >= 1, got {n_starts!r}")
    key = jax.random.PRNGKey(0) if key is None else key
    space = model.space
    u_c = space.to_unconstrained(params0)
    u_ref = u_c if u_ref is None else jnp.asarray(u_ref, jnp.float64)
    objective = Objective(model, problem, positions, u_ref, prior_width)
    rest = _solver_args(data, solver)
    d = rest[0]
    n_real, n = d.shape[0], space.size
    t0 = time.perf_counter()
    compiled = _minimise_batch.lower(objective, u_c, jnp.eye(n, dtype=jnp.float64),
                                     jnp.zeros((n_real * n_starts, n)),
                                     jnp.zeros(n_real * n_starts, int), *rest).compile()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    hessian = dict(n_starts=n_starts, solver=solver)
    if whiten is None:
        loss0, hess = evaluated_hessian(objective, data, u_c, **hessian)
        t_mat, t_inv = whitening(hess, prior_width)
    else:
        t_mat, t_inv = (np.asarray(a, dtype=float) for a in whiten)
        loss0 = float(evaluate(objective, u_c, data, **hessian)[0][0])
    if not np.isfinite(loss0):
        raise ValueError(f"the loss at the initial guess is not finite ({loss0})")
    t_compile += time.perf_counter() - t0  # the Hessian's evaluations with the compile
    if u_starts is None:
        u_starts = make_starts(space, u_c, t_mat, n_starts, key, jitter=jitter,
                               scale_range=scale_range, scales=scales)
    else:
        u_starts = np.asarray(u_starts, dtype=float)
        if u_starts.shape != (n_starts, space.size) or not np.all(np.isfinite(u_starts)):
            raise ValueError(f"u_starts must be finite of shape {(n_starts, space.size)}, got "
                             f"{u_starts.shape}")
    z0 = np.tile((u_starts - np.asarray(u_c)[None]) @ t_inv.T, (n_real, 1))
    head = (objective, u_c, jnp.asarray(t_mat))

    def run(z_flat, budget, fn=compiled, tail=rest):
        return jax.tree.map(np.asarray, jax.block_until_ready(
            fn(*head, jnp.asarray(z_flat), jnp.asarray(budget.ravel()), *tail)))

    t0 = time.perf_counter()
    screen = solver.screen_steps is not None and n_starts > solver.keep
    first = min(int(solver.screen_steps), int(solver.max_steps)) if screen \
        else int(solver.max_steps)
    steps0 = 0
    if solver.warm_start and n_real > 1:
        # realisation 0 from the starts; the preconditioner recomputed at its best fit, where
        # every realisation (0 again) starts: in those coordinates its loss is nearly
        # isotropic, which is what BFGS's first steps assume
        row0 = np.zeros((n_real, n_starts), bool)
        row0[0] = True
        out0 = run(z0, np.where(row0, first, 0))
        u_w = out0.u[0, np.argmin(np.where(np.isfinite(out0.loss[0]), out0.loss[0], np.inf))]
        t_mat, t_inv = whitening(evaluated_hessian(objective, data, u_w, **hessian)[1],
                                 prior_width)
        head = (objective, jnp.asarray(u_w), jnp.asarray(t_mat))
        z_w = np.tile((out0.u[0] - u_w[None]) @ t_inv.T, (n_real, 1))
        out = run(z_w, np.full(n_real * n_starts, first))
        steps0 = np.where(row0, out0.num_steps, 0)
    else:
        out = run(z0, np.full(n_real * n_starts, first))
    state = (out.u, out.z, out.loss, out.success, out.grad_norm, out.num_steps + steps0)
    screened = np.zeros((n_real, n_starts), bool)
    if screen and first < solver.max_steps:
        # still running after the screen (not stopped by their own test) and not among the
        # `keep` lowest losses of their realisation: left where they are
        running = out.budget_hit & np.isfinite(out.loss)
        rank = np.argsort(np.argsort(np.where(np.isfinite(out.loss), out.loss, np.inf),
                                     axis=1), axis=1)
        go_on = running & (rank < solver.keep)
        screened = running & ~go_on
        if np.any(go_on):
            again = run(state[1].reshape(-1, n), np.where(go_on, solver.max_steps - first, 0))
            state = _take(state, again, go_on)
    n_restarted = 0
    for _ in range(solver.restarts):
        stalled = state[3] & (state[4] > solver.gtol) & ~screened
        if not np.any(stalled):
            break
        n_restarted += int(stalled.sum())
        again = run(state[1].reshape(-1, n), np.where(stalled, solver.max_steps, 0))
        state = _take(state, again, stalled)
    n_polished = 0
    polish = solver.polish
    stalled = (state[4] > solver.gtol) & ~screened
    if polish is not None and np.any(stalled):
        n_polished = int(stalled.sum())
        tail = _solver_args(data, dataclasses.replace(polish, batch_size=solver.batch_size))
        again = run(state[1].reshape(-1, n), np.where(stalled, polish.max_steps, 0),
                    fn=_minimise_batch, tail=tail)
        state = _take(state, again, stalled & np.isfinite(again.loss)
                      & ~(again.loss > state[2]))
    u, z, loss, success, grad_norm, steps = state
    t_run = time.perf_counter() - t0
    converged = success & (grad_norm <= solver.gtol)
    best = np.argmin(np.where(np.isfinite(loss), loss, np.inf), axis=1)
    return Optimisation(u, loss, converged, steps, best, u_starts, loss0, t_compile, t_run,
                        (t_mat, t_inv), grad_norm, n_restarted, objective, solver.gtol,
                        n_polished, screened)
