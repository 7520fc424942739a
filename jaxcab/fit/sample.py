"""Posterior sampling of a fit set-up by NUTS (blackjax), started at the best fit (paper §3.2:
"estimating the posterior probability distribution ... with MCMC sampling").

The target, on the unconstrained parameters ``u`` of the set-up's
:class:`~jaxcab.fit.transforms.ParameterSpace`::

    log p(u) = log L(params(u))                   imaging, linear amplitudes at their optimum
             + log_prior(params(u))               user prior on the constrained values (default 0)
             + log |det d params / d u|           the transforms' Jacobian
             - |u - u_ref|² / (2 prior_width²)    the optimiser's weak regulariser

``log L`` is :func:`~jaxcab.likelihood.log_likelihood` plus the image-position term when
``positions`` is given (the macromodel), with the linear amplitudes solved at every step: the
profile likelihood, lenstronomy's default in its samplers (``source_marg=False``).
``marginalize=True`` integrates the amplitudes out under a flat prior instead (adds ``-1/2 log
det(A W A^T)``). It is not the default because that term makes NUTS diverge
(``examples/results/README.md`` §12). The log det grows without bound as the Sérsic and
shapelet columns become collinear (the ridge of :mod:`~jaxcab.likelihood.linear` caps it), so
its surface has sharp features along the source-shape parameters. With the default
``log_prior`` the prior is flat in the constrained parameters inside the transforms' domains (q
< 1, 0.5 < n < 8, ...). The weak Gaussian in ``u`` (same ``prior_width`` and ``u_ref`` as the
optimiser's loss, :mod:`~jaxcab.fit.optimise`) keeps the posterior proper along exactly flat
directions (the CAB's mass-sheet-like rescaling of the stretches with the source size, where a
flat prior times the log-transform's Jacobian ``exp(u)`` would drift to infinity). The
sampler's default ``prior_width`` is 1 (the optimiser's is 10: at 10 NUTS wanders along the
flat directions; ``examples/results/README.md`` §12).

Preconditioning: NUTS runs in whitened coordinates ``z``, ``u = u_best + T z`` with
``T T^T ~ H^-1`` (the optimiser's :func:`~jaxcab.fit.optimise.whitening`) from the Hessian
``H`` of ``-log p`` at the best fit (central differences of its gradient), so that the
posterior is close to a unit Gaussian and window adaptation (step size and diagonal mass
matrix, blackjax) converges in a few hundred steps even though the parameters differ in scale
by orders of magnitude. The Hessian must be taken at the best fit: the optimiser's, at its
initial guess, is wrong where the guess is far (the macromodel's global search starts from the
image positions alone), and NUTS then adapted step sizes of 1e-3-5e-2 with divergences.

Kernels in blackjax style: :func:`warmup` and :func:`sample_chunk` are pure functions of a
log density (jit them, as :func:`run_nuts` does); :func:`run_nuts` drives them chunk by chunk
with a log line per chunk; :func:`sample_posterior` is the entry point for a fit set-up and
returns a :class:`Posterior` (constrained samples, |mu| and log flux ratios per sample,
diagnostics).
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import dataclasses
import logging
import numbers
import time
from collections.abc import Callable, Mapping
from typing import NamedTuple

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
from blackjax.diagnostics import effective_sample_size, potential_scale_reduction
from jaxtyping import Array, Float

from jaxcab._checks import check_bool, is_int
from jaxcab.fit.optimise import fd_hessian_of, whitening
from jaxcab.fit.setups import AbstractSetup
from jaxcab.likelihood.imaging import log_likelihood
from jaxcab.likelihood.positions import ImagePositions
from jaxcab.likelihood.problem import CutoutData, CutoutProblem
from jaxcab.stats import log_flux_ratios

logger = logging.getLogger(__name__)

LogDensity = Callable[[Array], Array]


# ---------------------------------------------------------------------- the log density
def log_density(model, problem: CutoutProblem, data: CutoutData, *,
                positions: ImagePositions | None = None, prior_width: float = 10.0,
                u_ref=None, log_prior: Callable | None = None,
                marginalize: bool = False) -> LogDensity:
    """``log p(u)`` of the module docstring for one (non-batched) :class:`CutoutData`, as a
    plain (not compiled) function of the flat unconstrained vector ``u``. ``marginalize``:
    the amplitudes integrated out (flat prior) instead of profiled."""
    if not isinstance(model, AbstractSetup):
        raise TypeError(f"model must be a fit set-up (MacroModel or CABModel), got "
                        f"{type(model).__name__}")
    if data.batched:
        raise ValueError("log_density needs one data set, not a batch of realisations")
    space = model.space
    u_ref = jnp.zeros(space.size) if u_ref is None else jnp.asarray(u_ref, jnp.float64)

    def fn(u):
        params = space.to_constrained(u)
        res = log_likelihood(problem, data, *model.build(params), positions=positions,
                             marginalize=marginalize)
        lp = res.log_likelihood + space.log_det_jacobian(u)
        lp = lp - 0.5 * jnp.sum(((u - u_ref) / prior_width) ** 2) \
            - model.penalty(u, u_ref, params)
        if log_prior is not None:
            lp = lp + log_prior(params)
        return jnp.where(jnp.isfinite(lp), lp, -jnp.inf)  # NUTS rejects, never propagates NaN

    return fn


# ------------------------------------------------------------------------------ kernels
class Chain(NamedTuple):
    """Draws of :func:`sample_chunk` / :func:`run_nuts` (leading axis: draws):
    ``position`` (n, d), ``logdensity``, ``acceptance_rate``, ``is_divergent``,
    ``num_integration_steps`` (n,)."""

    position: Array
    logdensity: Array
    acceptance_rate: Array
    is_divergent: Array
    num_integration_steps: Array


def warmup(logdensity: LogDensity, key, position: Float[Array, " d"], num_steps: int, *,
           initial_step_size: float = 0.5, target_acceptance_rate: float = 0.8,
           max_num_doublings: int = 8):
    """Window adaptation (Stan's schedule: step size by dual averaging, diagonal mass
    matrix) of NUTS from ``position``. Pure; ``num_steps`` static. Returns ``(state,
    parameters)``: the final NUTS state and ``{"step_size", "inverse_mass_matrix"}``."""
    adapt = blackjax.window_adaptation(
        blackjax.nuts, logdensity, initial_step_size=initial_step_size,
        target_acceptance_rate=target_acceptance_rate,
        adaptation_info_fn=blackjax.adaptation.base.get_filter_adapt_info_fn(),
        max_num_doublings=max_num_doublings)
    (state, parameters), _ = adapt.run(key, position, num_steps=num_steps)
    return state, {"step_size": parameters["step_size"],
                   "inverse_mass_matrix": parameters["inverse_mass_matrix"]}


def sample_chunk(logdensity: LogDensity, key, state, step_size, inverse_mass_matrix,
                 num_samples: int, *, max_num_doublings: int = 8):
    """``num_samples`` NUTS transitions from ``state`` (a ``jax.lax.scan`` of
    ``nuts.step``). Pure; ``num_samples`` static. Returns ``(final state, Chain)``."""
    nuts = blackjax.nuts(logdensity, step_size, inverse_mass_matrix,
                         max_num_doublings=max_num_doublings)

    def one(st, k):
        st, info = nuts.step(k, st)
        return st, Chain(st.position, st.logdensity, info.acceptance_rate, info.is_divergent,
                         info.num_integration_steps)

    return jax.lax.scan(one, state, jax.random.split(key, num_samples))


def run_nuts(logdensity: LogDensity, key, position: Float[Array, " d"], *,
             num_warmup: int = 300, num_samples: int = 500, chunk_size: int = 100,
             max_num_doublings: int = 8, initial_step_size: float = 0.5,
             target_acceptance_rate: float = 0.8, progress: bool = True):
    """Warm-up then ``num_samples`` draws, compiled once (warm-up, one chunk shape and the
    last partial chunk), with a log line (logger ``jaxcab.fit.sample``, INFO, and a print when
    ``progress``) per chunk. Returns ``(Chain, parameters, timings)``, ``timings`` a dict of
    ``warmup_s``, ``sample_s`` (wall seconds, compile included)."""
    if num_warmup < 1 or num_samples < 2 or chunk_size < 1:
        raise ValueError(f"need num_warmup >= 1, num_samples >= 2, chunk_size >= 1; got "
                         f"{num_warmup}, {num_samples}, {chunk_size}")
    position = jnp.asarray(position, jnp.float64)
    if not np.isfinite(float(jax.jit(logdensity)(position))):
        raise ValueError("the log density at the initial position is not finite")
    k_warm, k_samp = jax.random.split(key)
    say = _reporter(progress)
    t0 = time.perf_counter()
    warm = jax.jit(lambda k, p: warmup(logdensity, k, p, num_warmup,
                                       initial_step_size=initial_step_size,
                                       target_acceptance_rate=target_acceptance_rate,
                                       max_num_doublings=max_num_doublings))
    state, parameters = jax.block_until_ready(warm(k_warm, position))
    t_warm = time.perf_counter() - t0
    say(f"NUTS warm-up: {num_warmup} steps in {t_warm:.1f} s, step size "
        f"{float(parameters['step_size']):.3g}")
    chunk = jax.jit(
        lambda k, s, eps, imm, n: sample_chunk(logdensity, k, s, eps, imm, n,
                                               max_num_doublings=max_num_doublings),
        static_argnums=4)
    t0 = time.perf_counter()
    parts, done = [], 0
    for i, k in enumerate(jax.random.split(k_samp, -(-num_samples // chunk_size))):
        n = min(chunk_size, num_samples - done)
        state, draws = chunk(k, state, parameters["step_size"],
                             parameters["inverse_mass_matrix"], n)
        draws = jax.tree.map(np.asarray, draws)
        parts.append(draws)
        done += n
        say(f"NUTS chunk {i + 1}: {done}/{num_samples} draws, acceptance "
            f"{draws.acceptance_rate.mean():.2f}, {int(draws.is_divergent.sum())} divergent, "
            f"{time.perf_counter() - t0:.1f} s")
    chain = Chain(*(np.concatenate(f) for f in zip(*parts, strict=True)))
    return chain, parameters, {"warmup_s": t_warm, "sample_s": time.perf_counter() - t0}


def _reporter(progress: bool):
    def say(msg):
        logger.info(msg)
        if progress:
            print(msg, flush=True)

    return say


def split_diagnostics(x: Float[np.ndarray, "n ..."]) -> tuple[np.ndarray, np.ndarray]:
    """``(ESS, split R-hat)`` per column of one chain ``x`` (n, ...): the chain is cut in
    two halves treated as two chains (blackjax's estimators)."""
    x = np.asarray(x, dtype=float)
    half = x.shape[0] // 2
    two = jnp.stack([x[:half], x[half:2 * half]])
    return (np.asarray(effective_sample_size(two)),
            np.asarray(potential_scale_reduction(two)))


# -------------------------------------------------------------------------- entry point
_INT_FIELDS = (("num_warmup", 1), ("num_samples", 2), ("chunk_size", 1), ("max_num_doublings", 1))
_POSITIVE_FIELDS = ("initial_step_size", "prior_width", "hessian_step")


@dataclasses.dataclass(frozen=True)
class NUTSOptions:
    """The sampler configuration of :func:`sample_posterior`: ``num_warmup`` (>= 1) window
    adaptation steps, then ``num_samples`` (>= 2) draws in compiled chunks of ``chunk_size``;
    ``max_num_doublings`` of a NUTS trajectory; ``initial_step_size`` and
    ``target_acceptance_rate`` (in (0, 1)) of the adaptation (:func:`run_nuts`);
    ``prior_width`` of the weak regulariser in ``u`` (module docstring); ``marginalize``: the
    amplitudes integrated out instead of profiled; ``hessian_step`` (in ``u``) of the
    preconditioner's finite differences; ``progress``: print a line per chunk. ``TypeError``
    for a field of the wrong type, ``ValueError`` for one out of range."""

    num_warmup: int = 300
    num_samples: int = 500
    chunk_size: int = 100
    max_num_doublings: int = 8
    initial_step_size: float = 0.5
    target_acceptance_rate: float = 0.8
    prior_width: float = 1.0
    marginalize: bool = False
    hessian_step: float = 1e-4
    progress: bool = True

    def __post_init__(self):
        for name, lo in _INT_FIELDS:
            v = getattr(self, name)
            if not is_int(v):
                raise TypeError(f"NUTSOptions.{name} must be an integer, got "
                                f"{type(v).__name__} {v!r}")
            if v < lo:
                raise ValueError(f"NUTSOptions.{name} must be >= {lo}, got {v}")
        for name in (*_POSITIVE_FIELDS, "target_acceptance_rate"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise TypeError(f"NUTSOptions.{name} must be a real number, got "
                                f"{type(v).__name__} {v!r}")
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"NUTSOptions.{name} must be finite and > 0, got {v!r}")
        if not self.target_acceptance_rate < 1:
            raise ValueError(f"NUTSOptions.target_acceptance_rate must be < 1, got "
                             f"{self.target_acceptance_rate!r}")
        for name in ("marginalize", "progress"):
            check_bool(getattr(self, name), f"NUTSOptions.{name}")

    @classmethod
    def of(cls, options, *, what: str = "options") -> NUTSOptions:
        """``options`` as a :class:`NUTSOptions`: one as given, a mapping of its fields (a
        campaign spec's ``sample_options`` table), or None (the defaults). ``TypeError`` for
        anything else and for a mapping with other keys."""
        if options is None:
            return cls()
        if isinstance(options, cls):
            return options
        if isinstance(options, Mapping):
            bad = sorted(set(options) - {f.name for f in dataclasses.fields(cls)})
            if bad:
                raise TypeError(f"{what}: unknown NUTS option(s) {bad}; the options are the "
                                f"fields of NUTSOptions: "
                                f"{[f.name for f in dataclasses.fields(cls)]}")
            return cls(**options)
        raise TypeError(f"{what} must be a NUTSOptions, a dict of its fields or None, got "
                        f"{type(options).__name__}")


@dataclasses.dataclass(frozen=True, eq=False)
class Posterior:
    """NUTS draws of a fit set-up's posterior (one chain).

    ``samples``: constrained parameters by name, each (n, ...); ``u`` (n, d) unconstrained;
    ``magnifications`` (n, 4) |mu| and ``log_flux_ratios`` (n, 6) ``[F01, ..., F23]`` per
    draw; ``logdensity`` (n,); ``acceptance_rate`` (mean), ``n_divergent``, ``divergent``
    (n,), ``num_integration_steps`` (n,); ``step_size``; ``ess_F``, ``rhat_F`` (6,) and
    ``ess_u``, ``rhat_u`` (d,): split-chain ESS and R-hat (:func:`split_diagnostics`);
    ``warmup_s``, ``sample_s``.
    """

    samples: dict[str, np.ndarray]
    u: np.ndarray
    magnifications: np.ndarray
    log_flux_ratios: np.ndarray
    logdensity: np.ndarray
    acceptance_rate: float
    n_divergent: int
    divergent: np.ndarray
    num_integration_steps: np.ndarray
    step_size: float
    ess_F: np.ndarray
    rhat_F: np.ndarray
    ess_u: np.ndarray
    rhat_u: np.ndarray
    warmup_s: float
    sample_s: float

    @property
    def n_samples(self) -> int:
        return self.u.shape[0]

    @property
    def covariance(self) -> np.ndarray:
        """(6, 6) sample covariance of the log flux ratios (Sigma_MCMC of Appendix C)."""
        return np.cov(self.log_flux_ratios, rowvar=False)

    @property
    def std(self) -> np.ndarray:
        """(6,) standard deviations of the log flux ratios."""
        return np.std(self.log_flux_ratios, axis=0, ddof=1)

    @property
    def half_width_50(self) -> np.ndarray:
        """(6,) half-width of the central 50% credible interval, (q75 - q25) / 2, of each
        marginal log flux ratio: the paper's macromodel sigma_ij (§4). For a Gaussian it is
        0.674 sigma (not rescaled: the paper's definition)."""
        q25, q75 = np.percentile(self.log_flux_ratios, [25.0, 75.0], axis=0)
        return 0.5 * (q75 - q25)


def sample_posterior(model, problem: CutoutProblem, data: CutoutData, params_best, *,
                     key=None, positions: ImagePositions | None = None, u_ref=None,
                     log_prior: Callable | None = None, whiten=None,
                     options: NUTSOptions | None = None, **option_fields) -> Posterior:
    """NUTS on the posterior of ``model`` (a :class:`MacroModel` or :class:`CABModel`) given
    one data set, started at the best fit ``params_best`` (constrained dict).

    ``positions``: the image-position term (as in the fit); ``u_ref``: the centre of the
    weak regulariser (default the best fit; pass the optimiser's to match its loss exactly);
    ``log_prior``: a function of the constrained parameters. ``whiten``: ``(T, T_inv)``
    preconditioner, default from the Hessian of ``-log p`` at the best fit (central
    differences of its gradient: 2 d gradient calls). ``options``: a :class:`NUTSOptions`,
    or its fields as keywords (``num_warmup``, ``num_samples``, ``prior_width``, ...; with
    ``options`` they replace its fields). Returns a :class:`Posterior`.
    """
    if options is None:
        options = NUTSOptions(**option_fields)
    elif not isinstance(options, NUTSOptions):
        raise TypeError(f"options must be a NUTSOptions, got {type(options).__name__}")
    elif option_fields:
        options = dataclasses.replace(options, **option_fields)
    key = jax.random.PRNGKey(0) if key is None else key
    space = model.space
    u_best = space.to_unconstrained(params_best)
    u_ref = u_best if u_ref is None else jnp.asarray(u_ref, jnp.float64)
    logp_u = log_density(model, problem, data, positions=positions,
                         prior_width=options.prior_width, u_ref=u_ref, log_prior=log_prior,
                         marginalize=options.marginalize)
    if whiten is None:
        grad = jax.jit(jax.grad(lambda u: -logp_u(u)))
        whiten = whitening(fd_hessian_of(grad, u_best, options.hessian_step), options.prior_width)
    t_mat = jnp.asarray(whiten[0], jnp.float64)

    def logp_z(z):  # log |det T| is a constant: left out
        return logp_u(u_best + t_mat @ z)

    chain, parameters, times = run_nuts(
        logp_z, key, jnp.zeros(space.size), num_warmup=options.num_warmup,
        num_samples=options.num_samples, chunk_size=options.chunk_size,
        max_num_doublings=options.max_num_doublings, initial_step_size=options.initial_step_size,
        target_acceptance_rate=options.target_acceptance_rate, progress=options.progress)
    u = np.asarray(u_best)[None] + chain.position @ np.asarray(t_mat).T
    params = jax.vmap(space.to_constrained)(jnp.asarray(u))
    mu = np.asarray(jax.jit(jax.vmap(model.magnifications))(params))
    fr = np.asarray(log_flux_ratios(mu))
    ess_f, rhat_f = split_diagnostics(fr)
    ess_u, rhat_u = split_diagnostics(u)
    return Posterior(
        samples={k: np.asarray(v) for k, v in params.items()}, u=u, magnifications=mu,
        log_flux_ratios=fr, logdensity=chain.logdensity,
        acceptance_rate=float(np.mean(chain.acceptance_rate)),
        n_divergent=int(np.sum(chain.is_divergent)), divergent=chain.is_divergent,
        num_integration_steps=chain.num_integration_steps,
        step_size=float(parameters["step_size"]), ess_F=ess_f, rhat_F=rhat_f, ess_u=ess_u,
        rhat_u=rhat_u, warmup_s=times["warmup_s"], sample_s=times["sample_s"],
    )
