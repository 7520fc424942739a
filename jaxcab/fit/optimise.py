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
gradient, :func:`fd_hessian`). One unit of ``z`` is then about one
standard deviation, so BFGS's step control and ``atol`` are in units of sigma.

Multi-start (:func:`make_starts`): start 0 is the guess; the others move the source scale
parameters (shapelet ``beta`` and Sérsic ``R``, the known multimodality of the Sérsic +
shapelets likelihood: DESIGN.md) over a log grid spanning ``scale_range`` and add a Gaussian
jitter of ``jitter`` sigma (whitened units) to every parameter. The best finite final loss
wins (per realisation).

Convergence: ``optx.minimise(..., throw=False)``; a fit is ``converged`` iff its optimistix
result is ``RESULTS.successful`` (a run stopped by ``max_steps`` or a failed line search is
not) and its final loss is finite. Nothing is dropped or hidden: every start and realisation
keeps its loss, steps and flag.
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
from jaxcab.likelihood.positions import ImagePositions
from jaxcab.likelihood.problem import CutoutData, CutoutProblem

#: parameters spread by the multi-start (the source scales of DESIGN.md's known trap)
SOURCE_SCALES = ("beta_shapelets", "R_sersic")


def _loss_u(model, problem, positions, prior_width, u_ref, u, d, var, fixed, noise):
    params = model.space.to_constrained(u)
    lens, src, ps = model.build(params)
    res = log_likelihood(problem, CutoutData(d, var, noise, fixed), lens, src, ps,
                         positions=positions)
    prior = 0.5 * jnp.sum(((u - u_ref) / prior_width) ** 2) + model.gauge_penalty(u, u_ref)
    return -res.log_likelihood + prior


def loss_function(model, problem: CutoutProblem, *, positions: ImagePositions | None = None,
                  prior_width: float = 10.0, u_ref=None):
    """The loss ``fn(u, data) = -log L + weak prior`` of unconstrained parameters ``u`` and
    one (non-batched) :class:`CutoutData`, as a plain function (not compiled)."""
    u_ref = jnp.zeros(model.space.size) if u_ref is None else jnp.asarray(u_ref)

    def fn(u, data: CutoutData):
        return _loss_u(model, problem, positions, prior_width, u_ref, u, data.data,
                       data.solve_variance, data.fixed_variance, data.noise)

    return fn


@eqx.filter_jit
def _value_and_grad(model, problem, positions, prior_width, u_ref, u, d, var, fixed, noise):
    return jax.value_and_grad(_loss_u, argnums=5)(model, problem, positions, prior_width, u_ref,
                                                  u, d, var, fixed, noise)


def fd_hessian_of(grad_fn, u, step: float = 1e-4) -> np.ndarray:
    """Symmetrised Hessian of a function by central differences of its (compiled) gradient
    ``grad_fn(u) -> (n,)``: 2 n gradient calls."""
    u = np.asarray(u, dtype=float)
    n = u.size
    hess = np.empty((n, n))
    for i in range(n):
        e = np.zeros(n)
        e[i] = step
        hess[i] = (np.asarray(grad_fn(jnp.asarray(u + e)))
                   - np.asarray(grad_fn(jnp.asarray(u - e)))) / (2.0 * step)
    return 0.5 * (hess + hess.T)


def fd_hessian(args, u, step: float = 1e-4) -> tuple[float, np.ndarray]:
    """``(loss(u), Hessian)`` of the optimiser's loss by central differences of its compiled
    gradient (:func:`fd_hessian_of`; compiling ``jax.hessian`` of the likelihood costs ~50 s
    on 2 cores, the gradient, which the optimiser needs anyway, ~15 s). ``args``: the loss
    arguments (``u`` among them, replaced)."""
    rest = args[6:]
    loss0, _ = _value_and_grad(*args[:5], jnp.asarray(u, jnp.float64), *rest)

    def grad_fn(v):
        return _value_and_grad(*args[:5], v, *rest)[1]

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
    loss: Array
    converged: Array
    num_steps: Array


#: how many times the batched minimiser has been traced (= compiled), per model class: a fit
#: of another lens with the same shapes (sign pattern, cutout placement, ...) adds none
TRACE_COUNT: collections.Counter = collections.Counter()


@eqx.filter_jit
def _minimise_batch(model, problem, positions, prior_width, u_ref, u_c, t_mat, z0, d, var,
                    fixed, noise, rtol, atol, max_steps: int, batch_size: int):
    TRACE_COUNT[type(model).__name__] += 1
    def fn(z, args):
        return _loss_u(model, problem, positions, prior_width, u_ref, u_c + t_mat @ z, *args,
                       noise)

    solver = optx.BFGS(rtol=rtol, atol=atol)

    def one(z_start, d1, v1, f1):
        args = (d1, v1, f1)
        sol = optx.minimise(fn, solver, z_start, args, max_steps=max_steps, throw=False)
        loss = fn(sol.value, args)
        ok = (sol.result == optx.RESULTS.successful) & jnp.isfinite(loss)
        return _Batch(u_c + t_mat @ sol.value, loss, ok, sol.stats["num_steps"])

    n_real, n_starts = d.shape[0], z0.shape[0]

    def member(i):  # fit i of the flattened (realisation, start) grid
        r = i // n_starts
        return one(z0[i % n_starts], d[r], var[r], None if fixed is None else fixed[r])

    out = jax.lax.map(member, jnp.arange(n_real * n_starts), batch_size=batch_size)
    return jax.tree.map(lambda a: a.reshape(n_real, n_starts, *a.shape[1:]), out)


def default_batch_size() -> int:
    """Fits run together (vmapped) per iteration of the loop over (realisation, start) pairs
    by default: 1 on CPU (a vmapped BFGS while loop runs every member until the slowest has
    stopped: the 30-realisation CAB benchmark ran in 114-116 s vmapped, 46-51 s one by one,
    on 2 cores), all at once (0) on an accelerator, where the batch is what fills the device."""
    return 1 if jax.default_backend() == "cpu" else 0


@dataclasses.dataclass(frozen=True)
class Optimisation:
    """Raw result of :func:`minimise`: ``u`` (n_real, n_starts, n) unconstrained optima,
    ``loss``, ``converged``, ``num_steps`` (n_real, n_starts), ``best`` (n_real,) index of the
    best start, ``u_starts`` (n_starts, n), ``loss_start`` (loss of the guess on the first
    data set), ``compile_s``, ``run_s`` (wall seconds; compile includes the Hessian's),
    ``whiten`` the preconditioner ``(T, T_inv)`` used (pass it back to repeat a fit)."""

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

    @property
    def u_best(self) -> np.ndarray:
        return self.u[np.arange(self.u.shape[0]), self.best]

    @property
    def loss_best(self) -> np.ndarray:
        return self.loss[np.arange(self.loss.shape[0]), self.best]

    @property
    def converged_best(self) -> np.ndarray:
        return self.converged[np.arange(self.converged.shape[0]), self.best]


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


def minimise(model, problem: CutoutProblem, data: CutoutData, params0, *,
             positions: ImagePositions | None = None, n_starts: int = 1, key=None,
             jitter: float = 1.0, scale_range: tuple[float, float] = (1 / 3, 3.0),
             prior_width: float = 10.0, rtol: float = 1e-8, atol: float = 1e-5,
             max_steps: int = 500, whiten=None, u_starts=None, u_ref=None,
             scales: Sequence[str] = SOURCE_SCALES, batch_size: int | None = None) -> Optimisation:
    """Minimise the loss of ``model`` from the guess ``params0`` (constrained, validated) on
    every realisation of ``data`` (batched or not) and every start, in one compiled call.

    ``whiten``: ``(T, T_inv)`` to reuse (e.g. the same preconditioner for separate fits);
    default from the Hessian at the guess on the first data set. ``atol`` is in sigma units
    of the whitened coordinates, ``rtol`` relative (optimistix's Cauchy criterion on the
    parameters and the loss). ``u_starts``: explicit unconstrained starts ``(n_starts, n)``
    (e.g. :func:`jaxcab.fit.global_search.spread_starts`) instead of :func:`make_starts`
    around the guess; the guess stays the preconditioner's centre and ``u_ref``. Returns an
    :class:`Optimisation`. ``u_ref``: the centre of the weak prior (default the guess).
    ``scales``: the parameters :func:`make_starts` spreads over ``scale_range``.
    ``batch_size``: how many of the ``n_real x n_starts`` fits advance together (vmapped) in
    the compiled loop over them (``jax.lax.map``); 0: all at once; default
    :func:`default_batch_size` (1 on CPU, 0 on an accelerator).
    """
    if n_starts < 1 or max_steps < 1:
        raise ValueError(f"n_starts and max_steps must be >= 1, got {n_starts}, {max_steps}")
    batch_size = default_batch_size() if batch_size is None else batch_size
    if not is_int(batch_size) \
            or batch_size < 0:
        raise ValueError(f"batch_size must be an integer >= 0 (0: all fits at once), got "
                         f"{batch_size!r}")
    batch_size = int(batch_size)  # static in the compiled call (a numpy integer would trace)
    key = jax.random.PRNGKey(0) if key is None else key
    space = model.space
    u_c = space.to_unconstrained(params0)
    u_ref = u_c if u_ref is None else jnp.asarray(u_ref, jnp.float64)
    d, var, fixed = _as_batch(data)
    f0 = None if fixed is None else fixed[0]
    t0 = time.perf_counter()
    largs = (model, problem, positions, prior_width, u_ref, u_c, d[0], var[0], f0, data.noise)
    if whiten is None:
        loss0, hess = fd_hessian(largs, u_c)
        t_mat, t_inv = whitening(hess, prior_width)
    else:
        t_mat, t_inv = (np.asarray(a, dtype=float) for a in whiten)
        loss0 = float(_value_and_grad(*largs)[0])
    if not np.isfinite(loss0):
        raise ValueError(f"the loss at the initial guess is not finite ({loss0})")
    t_hess = time.perf_counter() - t0
    if u_starts is None:
        u_starts = make_starts(space, u_c, t_mat, n_starts, key, jitter=jitter,
                               scale_range=scale_range, scales=scales)
    else:
        u_starts = np.asarray(u_starts, dtype=float)
        if u_starts.shape != (n_starts, space.size) or not np.all(np.isfinite(u_starts)):
            raise ValueError(f"u_starts must be finite of shape {(n_starts, space.size)}, got "
                             f"{u_starts.shape}")
    z0 = jnp.asarray((u_starts - np.asarray(u_c)[None]) @ t_inv.T)
    # rtol, atol as arrays: traced, so changing them does not recompile
    args = (model, problem, positions, prior_width, u_ref, u_c, jnp.asarray(t_mat), z0, d,
            var, fixed, data.noise, jnp.asarray(rtol, jnp.float64),
            jnp.asarray(atol, jnp.float64), max_steps, batch_size)
    t0 = time.perf_counter()
    compiled = _minimise_batch.lower(*args).compile()
    t_compile = time.perf_counter() - t0 + t_hess
    t0 = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    t_run = time.perf_counter() - t0
    loss = np.asarray(out.loss)
    best = np.argmin(np.where(np.isfinite(loss), loss, np.inf), axis=1)
    return Optimisation(np.asarray(out.u), loss, np.asarray(out.converged),
                        np.asarray(out.num_steps), best, u_starts, loss0, t_compile, t_run,
                        (t_mat, t_inv))
