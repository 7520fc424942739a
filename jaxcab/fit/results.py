"""Fit entry points and their results: :func:`fit_macromodel` -> :class:`FitResult`,
:func:`fit_cab` -> :class:`CABResult`.

Both work on a :class:`~jaxcab.mocks.Mock` (data, instrument, cutouts) or an
:class:`~jaxcab.observation.Observation` (a user's own image; no truth, so ``init="truth"``
needs ``Observation.from_mock``; ``fit_cab`` resamples the residuals of its ``init`` fit,
:mod:`jaxcab.fit.resample`). Flux ratios follow :mod:`jaxcab.stats`: natural logarithms,
``[F01, F02, F03, F12, F13, F23]``, image k = cutout k.

- macromodel: ``|mu|`` of the fitted lens at the fitted image positions;
- CAB: ``|lambda_rad lambda_tan|`` of each cutout's model at theta0 (paper Eq. mag_CAB), per
  noise realisation; the estimator is the 6-D geometric median over the *converged*
  realisations (paper Eq. log_FR_estimator); the failed ones stay in ``per_realization`` and
  ``converged``.

Uncertainties (``sample=True``; NUTS, :mod:`jaxcab.fit.sample`): macromodel ``covariance`` =
the 6 x 6 covariance of the flux-ratio draws, ``sigma`` = the half-width of their central 50%
credible interval (the paper's choice, §4), ``sigma_std`` their std; CAB: NUTS on one
realisation gives Sigma_MCMC, ``sigma_stat`` = Sigma_stat (Sigma_MCMC / N_s or the empirical
fallback, :func:`jaxcab.stats.statistical_covariance`), ``sigma_sys`` = Sigma_sys from
``(sigma_s, c)``, ``covariance`` = their sum, ``sigma`` = sqrt of its diagonal. CAB with
``sample="laplace"``: the same budget with the Laplace (Fisher) covariance of the flux ratios
at that realisation's best fit in place of Sigma_MCMC (no draws; Fisher/NUTS 0.9-1.1 on the
test mock of ``examples/fisher_vs_nuts.py``). With ``sample=False`` (the default) all of them
stay ``None``: nothing is faked.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcab.fit.global_search import check_image_positions, search_starts
from jaxcab.fit.models import (
    CABModel,
    MacroModel,
    cab_magnifications,
    cab_model_from_lens,
    lens_light_params,
    macro_params,
    source_params,
    with_lens_light,
)
from jaxcab.fit.optimise import Optimisation, minimise
from jaxcab.fit.resample import residual_realizations
from jaxcab.fit.sample import DEFAULT_SIGMA_S, Posterior, cab_uncertainty, sample_posterior
from jaxcab.fit.transforms import amplitude_angle, q_phi_from_ellipticity
from jaxcab.imaging.cutouts import stack_cutouts
from jaxcab.lensing import magnification
from jaxcab.likelihood.positions import DEFAULT_SIGMA_ASTRO, ImagePositions
from jaxcab.likelihood.problem import exclude_pixels, make_data, problem_for
from jaxcab.mocks.mock import Mock
from jaxcab.mocks.sources import SersicSourceParams
from jaxcab.observation import Observation
from jaxcab.stats import geometric_median, log_flux_ratios

MODELS = ("epl_shear", "epl_shear_multipoles")
#: the factors over which the polish spreads the best start's source scales
POLISH_SCALE_RANGE = (0.25, 4.0)


def _np(params) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in params.items()}


@dataclasses.dataclass(frozen=True, eq=False)
class FitResult:
    """A macromodel fit. ``params``: best-fit constrained parameters (names:
    :mod:`jaxcab.fit.models`); ``derived``: q, phi, gamma_ext, phi_ext (and a_m, phi_m) of
    the lens; ``magnifications`` (4,) |mu| and ``log_flux_ratios`` (6,) at the fitted image
    positions; ``loss`` (-log L + weak prior) and ``converged`` of the best start;
    ``start_losses``, ``start_converged``, ``start_steps`` (n_starts,) of every start;
    ``loss_start`` (the guess); ``compile_s``, ``run_s``. With ``sample=True``:
    ``posterior`` (:class:`~jaxcab.fit.sample.Posterior`), ``covariance`` (6, 6) of the
    flux-ratio draws, ``sigma`` (6,) half-width of their central 50% credible interval (the
    paper's macromodel sigma_ij), ``sigma_std`` (6,) their std; otherwise None.

    ``start_*`` are those of the multi-start stage; ``search`` records the rest:
    ``"info"`` (:class:`~jaxcab.fit.global_search.SearchInfo` of the point-source stage, None
    with an ``init``), ``"polish_losses"``, ``"polish_converged"``, ``"polish_steps"`` (the
    restart from the best start with the preconditioner recomputed there) and
    ``"best_stage"`` ("starts" | "polish")."""

    model: MacroModel
    params: dict[str, np.ndarray]
    derived: dict[str, float]
    magnifications: np.ndarray
    log_flux_ratios: np.ndarray
    loss: float
    converged: bool
    start_losses: np.ndarray
    start_converged: np.ndarray
    start_steps: np.ndarray
    loss_start: float
    compile_s: float
    run_s: float
    covariance: np.ndarray | None = None
    sigma: np.ndarray | None = None
    sigma_std: np.ndarray | None = None
    posterior: Posterior | None = None
    search: dict | None = None

    @property
    def lens(self):
        """The fitted lens object."""
        return self.model.lens({k: jnp.asarray(v) for k, v in self.params.items()})


@dataclasses.dataclass(frozen=True, eq=False)
class CABResult:
    """A CAB fit over ``N_s`` noise realisations.

    ``params``: best-fit constrained parameters, each with a leading ``N_s`` axis;
    ``per_realization`` (N_s, 6) log flux ratios; ``log_flux_ratios`` (6,) their geometric
    median over the converged realisations (NaN if none converged); ``converged`` (N_s,)
    (best start of each realisation), ``converged_all``; ``losses``, ``steps``
    (N_s, n_starts); ``best`` (N_s,) start index; ``loss_start`` (the guess on realisation
    0); ``compile_s``, ``run_s`` (the one vmapped call); ``whiten`` the optimiser's
    preconditioner (``minimise(whiten=...)`` repeats a fit exactly). With ``sample=True``
    (Appendix C): ``posterior`` (NUTS on realisation ``sampled_realization``),
    ``sigma_stat`` (6, 6) Sigma_stat and ``stat_kind`` ("mcmc" | "empirical"; with
    ``sample="laplace"`` "laplace" | "empirical" and no ``posterior``),
    ``sigma_sys`` (6, 6) Sigma_sys of ``(sigma_s, c)``, ``covariance`` (6, 6) their sum,
    ``sigma`` (6,) sqrt of its diagonal; otherwise None. ``excluded_pixels``: cutout pixels
    left out of the likelihood (``fit_cab(exclude=...)``).
    """

    model: CABModel
    init: dict[str, np.ndarray]
    params: dict[str, np.ndarray]
    per_realization: np.ndarray
    log_flux_ratios: np.ndarray
    converged: np.ndarray
    losses: np.ndarray
    steps: np.ndarray
    best: np.ndarray
    loss_start: float
    compile_s: float
    run_s: float
    whiten: tuple[np.ndarray, np.ndarray]
    covariance: np.ndarray | None = None
    sigma: np.ndarray | None = None
    sigma_stat: np.ndarray | None = None
    sigma_sys: np.ndarray | None = None
    stat_kind: str | None = None
    sigma_s: float | None = None
    c: float | None = None
    posterior: Posterior | None = None
    sampled_realization: int | None = None
    excluded_pixels: int = 0

    @property
    def converged_all(self) -> bool:
        return bool(np.all(self.converged))

    @property
    def n_converged(self) -> int:
        return int(np.sum(self.converged))

    def empirical_covariance(self, sigma_s: float = DEFAULT_SIGMA_S,
                             c: float | None = None) -> np.ndarray | None:
        """(6, 6) covariance of the prediction without NUTS: the covariance of the converged
        realisations' best fits divided by their number (the standard error of their mean,
        the counterpart of Sigma_MCMC / N_s) plus Sigma_sys(sigma_s, c) (``c`` default
        ``sqrt(DEFAULT_PCC) sigma_s``); None with fewer than 2 converged realisations."""
        from jaxcab.fit.sample import DEFAULT_PCC
        from jaxcab.stats import systematic_covariance_matrix

        ok = np.asarray(self.converged) & np.all(np.isfinite(self.per_realization), axis=1)
        if ok.sum() < 2:
            return None
        c = float(np.sqrt(DEFAULT_PCC) * sigma_s) if c is None else float(c)
        stat = np.cov(self.per_realization[ok], rowvar=False) / ok.sum()
        return stat + systematic_covariance_matrix(sigma_s, c)


# ------------------------------------------------------------------------------ helpers
def _problem_and_data(mock_or_data, images=None):
    """``(mock_or_obs, problem, data)`` of a :class:`Mock` or an
    :class:`~jaxcab.observation.Observation` (its data, or ``images``: frames or cutout
    stacks, one or a batch)."""
    if not isinstance(mock_or_data, Mock | Observation):
        raise ValueError(
            "fits take a jaxcab Mock or an Observation (jaxcab.observation: make_observation, "
            f"Observation.from_mock, jaxcab.io.fits.read_observation), got "
            f"{type(mock_or_data).__name__}"
        )
    mock = mock_or_data
    if len(mock.cutouts) != 4:
        raise ValueError(f"a quad fit needs 4 cutouts, got {len(mock.cutouts)}")
    problem = problem_for(mock)
    data = _make_data(mock, problem, mock.data if images is None else images)
    return mock, problem, data


def _make_data(mock, problem, images):
    """:func:`make_data` with the observation's rms map, if it has one (stacked on the
    cutouts and broadcast over a batch; pixels outside the cutouts may be masked: inf)."""
    rms = mock.noise_map if isinstance(mock, Observation) else None
    if rms is None:
        return make_data(problem, images, mock.noise)
    images = np.asarray(images, dtype=float)
    if images.shape[-2:] == problem.frame.shape:
        images = np.asarray(stack_cutouts(images, problem.cutouts)[0])
    mask = np.asarray(problem.mask)
    rms_stack = np.where(mask, np.asarray(stack_cutouts(np.where(np.isfinite(rms), rms, 1.0),
                                                       problem.cutouts)[0]), 1.0)
    if images.shape[-3:] != rms_stack.shape:
        raise ValueError(f"images of shape {images.shape} match neither the frame "
                         f"{problem.frame.shape} nor the cutouts {rms_stack.shape}")
    return make_data(problem, images, mock.noise,
                     noise_map=np.broadcast_to(rms_stack, images.shape))


def lens_light_components(mock, lens_light="auto", image_positions=None) -> list[dict] | None:
    """The lens-light components a fit models (their values: the initial guess).

    ``"auto"``: a :class:`Mock` made with lens light -> its true components
    (``settings["lens_light"]``); anything else -> none. ``None``, ``False`` or 0: none. An
    integer L >= 1: L generic elliptical Sérsics at the frame origin (the lens centre by
    convention), R_sersic = (0.5, 0.15, 1.5, ...) x the images' mean distance from it, n = 4,
    q = 0.9. A list of dicts (``R_sersic``, ``n_sersic``, ``q``, ``phi``, optional
    ``center_x``, ``center_y`` default 0): as given."""
    if isinstance(lens_light, str):
        if lens_light != "auto":
            raise ValueError(f"lens_light must be 'auto', None, an int or a list of dicts, "
                             f"got {lens_light!r}")
        comps = mock.settings.get("lens_light") if isinstance(mock, Mock) else None
        return [dict(c) for c in comps] if comps else None
    if lens_light is None or lens_light is False or (
            isinstance(lens_light, int | np.integer) and lens_light == 0):
        return None
    if isinstance(lens_light, int | np.integer) and not isinstance(lens_light, bool):
        if lens_light < 0:
            raise ValueError(f"lens_light must be >= 0 components, got {lens_light}")
        x, y = _quasar_positions(mock) if image_positions is None else image_positions
        r = float(np.mean(np.hypot(np.asarray(x), np.asarray(y))))
        factors = [0.5, 0.15, 1.5, 0.05, 4.0]
        return [dict(R_sersic=factors[k % 5] * r, n_sersic=4.0, q=0.9, phi=0.0,
                     center_x=0.0, center_y=0.0) for k in range(int(lens_light))]
    if isinstance(lens_light, list | tuple) and lens_light and all(
            isinstance(c, dict) for c in lens_light):
        return [{"center_x": 0.0, "center_y": 0.0, **c} for c in lens_light]
    raise ValueError(f"lens_light must be 'auto', None, an int or a list of dicts, got "
                     f"{lens_light!r}")


def _quasar_positions(mock) -> tuple[np.ndarray, np.ndarray]:
    """The measured image positions: an Observation's, or the mock's true ones."""
    if isinstance(mock, Observation):
        return np.asarray(mock.x_images), np.asarray(mock.y_images)
    return np.asarray(mock.truth.x_images), np.asarray(mock.truth.y_images)


def _truth_source(mock: Mock, beta_frac: float = 0.5) -> dict:
    """Source entries from the mock's truth: its Sérsic, or for a real-galaxy host a generic
    Sérsic (R = 0.2", n = 1, q = 0.9) at the host centre. Shapelet beta = beta_frac R."""
    s = mock.truth.source
    if isinstance(s, SersicSourceParams):
        return source_params(s.R_sersic, s.n_sersic, s.q, s.phi, s.center_x, s.center_y,
                             beta_frac * s.R_sersic)
    return source_params(0.2, 1.0, 0.9, 0.0, s.center_x, s.center_y, beta_frac * 0.2)


def _derived_macro(model: MacroModel, params) -> dict[str, float]:
    q, phi = q_phi_from_ellipticity(params["e_lens"])
    g, phi_ext = amplitude_angle(params["gamma_ext"], 2)
    out = {"q": float(q), "phi": float(phi), "gamma_ext": float(g), "phi_ext": float(phi_ext)}
    if model.multipoles:
        for m in (1, 3, 4):
            a, ph = amplitude_angle(params[f"multipole_{m}"], m)
            out[f"a{m}"], out[f"phi{m}"] = float(a), float(ph)
    return out


# -------------------------------------------------------------------------- entry points
def fit_macromodel(
    mock_or_data,
    model: str = "epl_shear",
    seed: int = 0,
    *,
    init: str | dict | None = None,
    n_starts: int = 8,
    max_steps: int = 500,
    jitter: float = 1.0,
    sigma_astro: float = DEFAULT_SIGMA_ASTRO,
    image_positions=None,
    n_candidates: int = 64,
    polish: bool = True,
    sample: bool = False,
    sample_options: dict | None = None,
    lens_light="auto",
    n_max: int = 5,
    **minimise_options: Any,
) -> FitResult:
    """Best-fit macromodel (EPL + shear [+ multipoles]) of the four cutouts.

    ``init``: None (the global search of :mod:`jaxcab.fit.global_search`: ``n_candidates``
    SIE + shear lenses fitted to the measured image positions, the distinct ones ranked by
    the full loss, the best ``n_starts`` of them with the source scales spread),
    ``"truth"`` (the mock's true lens and source: for tests), or a parameter dict (``n_starts``
    starts around it: source scales spread and ``jitter``, see :mod:`jaxcab.fit.optimise`).
    The starts run vmapped in one compiled call; every start is reported. With ``polish``
    (default) the best start is restarted (``n_starts`` starts, the preconditioner
    recomputed at it, ``jitter`` / 2, the source scales spread again over
    ``POLISH_SCALE_RANGE`` around the best ones: the shapelet ``beta`` has nearby optima a
    few units of loss apart; the same compiled call) and the better of the two stages is
    kept. ``image_positions``: the measured ``(x, y)`` of the four
    images (arcsec; default the mock's): they seed the point sources and the search.
    ``sigma_astro``: rms of the image-position term (arcsec). ``sample``: NUTS from the
    best fit (:func:`~jaxcab.fit.sample.sample_posterior`, options ``sample_options``) fills
    ``covariance``, ``sigma``, ``sigma_std``, ``posterior``. ``lens_light``: the deflector's
    light, elliptical Sérsics solved linearly with the other amplitudes (see
    :func:`lens_light_components`; default ``"auto"``: modelled on a mock made with it, its
    true shapes as the initial guess for every ``init``). ``n_max``: the shapelet order of
    the source (the paper's 5). Other keywords go to :func:`~jaxcab.fit.optimise.minimise`.
    """
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    mock, problem, data = _problem_and_data(mock_or_data)
    setup = MacroModel(multipoles=model == "epl_shear_multipoles", n_max=n_max)
    if image_positions is None:
        image_positions = _quasar_positions(mock)
    x_obs, y_obs = check_image_positions(*image_positions)
    comps = lens_light_components(mock, lens_light, (x_obs, y_obs))
    ll0 = None if comps is None else lens_light_params(comps)  # the lens-light guess
    if comps is not None:
        setup = dataclasses.replace(setup, n_lens_light=len(comps))
    positions = ImagePositions(sigma_astro)
    key = jax.random.PRNGKey(seed)
    info, u_starts = None, None
    if init is None:
        params0, u_starts, info = search_starts(
            setup, problem, data, positions, x_obs, y_obs, n_starts=n_starts,
            n_candidates=n_candidates, seed=seed,
            prior_width=minimise_options.get("prior_width", 10.0),
            extra=ll0)
    elif isinstance(init, str):
        if init != "truth":
            raise ValueError(f"init must be None, 'truth' or a parameter dict, got {init!r}")
        t = mock.truth
        # the truth's lens and source with the measured image positions
        params0 = macro_params(t.lens_params, _truth_source(mock), x_obs, y_obs,
                               multipoles=setup.multipoles)
        params0.update(ll0 or {})
    elif isinstance(init, dict):
        params0 = dict(init)
        if not any(k.startswith("lens_light_") for k in params0):
            params0.update(ll0 or {})
        setup.space.validate(params0)  # names, shapes, domains, finite: ValueError
    else:
        raise ValueError(f"init must be None, 'truth' or a parameter dict, got {init!r}")
    u_ref = setup.space.to_unconstrained(params0)
    opt = minimise(setup, problem, data, params0, positions=positions, n_starts=n_starts,
                   key=key, jitter=jitter, max_steps=max_steps, u_starts=u_starts,
                   u_ref=u_ref, **minimise_options)
    search = {"info": info, "best_stage": "starts"}
    final = opt
    if polish:
        best = setup.space.to_constrained(jnp.asarray(opt.u_best[0]))
        opt2 = minimise(setup, problem, data, best, positions=positions, n_starts=n_starts,
                        key=jax.random.fold_in(key, 2), jitter=0.5 * jitter,
                        scale_range=POLISH_SCALE_RANGE, max_steps=max_steps, u_ref=u_ref,
                        **minimise_options)
        search.update(polish_losses=opt2.loss[0], polish_converged=opt2.converged[0],
                      polish_steps=opt2.num_steps[0])
        if _better(opt2, opt):
            search["best_stage"] = "polish"
            final = opt2
    result = dataclasses.replace(_macro_result(setup, opt, final), search=search)
    if not sample:
        return result
    post = sample_posterior(setup, problem, data, result.params, positions=positions,
                            **_sample_kwargs(setup, params0, seed, sample_options))
    return dataclasses.replace(result, covariance=post.covariance, sigma=post.half_width_50,
                               sigma_std=post.std, posterior=post)


def _better(a: Optimisation, b: Optimisation) -> bool:
    """Whether ``a``'s best start has a lower (finite) loss than ``b``'s."""
    la, lb = float(a.loss_best[0]), float(b.loss_best[0])
    return bool(np.isfinite(la) and (la < lb or not np.isfinite(lb)))


def _sample_kwargs(setup, params0, seed, sample_options):
    """The sampler's keywords: a key from ``seed``, the regulariser's centre ``u_ref``, then
    ``sample_options`` (the sampler's own defaults: prior_width 1, the preconditioner from
    the Hessian at the best fit, profiled amplitudes).

    ``u_ref``: for CAB the optimiser's (the init, which fixes the flat mass-sheet-like
    direction the same way as the fit); for the macromodel the best fit itself -- its guess
    may be far from the optimum (the global search starts from the image positions alone),
    and a width-1 Gaussian around it would pull the posterior off the likelihood's mode.
    Measured on the demo's quick baseline mock (CAB, 100 + 100 steps): with the optimiser's
    preconditioner and marginalised amplitudes (the former defaults) NUTS was stuck (step
    size 9e-4, split R-hat up to 3.4, flux-ratio std 0.002); with the defaults, step 0.14,
    R-hat < 1.0 and std 0.05-0.09."""
    kw = dict(key=jax.random.fold_in(jax.random.PRNGKey(seed), 1))
    if isinstance(setup, CABModel):
        kw["u_ref"] = setup.space.to_unconstrained(params0)
    kw.update(sample_options or {})
    return kw


def _macro_result(setup: MacroModel, opt: Optimisation,
                  final: Optimisation | None = None) -> FitResult:
    """The result of the multi-start stage ``opt`` (``start_*``, ``loss_start``) with the
    best fit of ``final`` (default ``opt``; e.g. the polish); times summed."""
    stages = [opt] if final is None or final is opt else [opt, final]
    final = stages[-1]
    params = setup.space.to_constrained(jnp.asarray(final.u_best[0]))
    mu = np.abs(np.asarray(magnification(setup.lens(params), params["ps_x"], params["ps_y"])))
    return FitResult(
        model=setup, params=_np(params), derived=_derived_macro(setup, params),
        magnifications=mu, log_flux_ratios=np.asarray(log_flux_ratios(mu)),
        loss=float(final.loss_best[0]), converged=bool(final.converged_best[0]),
        start_losses=opt.loss[0], start_converged=opt.converged[0],
        start_steps=opt.num_steps[0], loss_start=opt.loss_start,
        compile_s=sum(o.compile_s for o in stages), run_s=sum(o.run_s for o in stages),
    )


def cab_init(mock: Mock, init, lens_light="auto") -> tuple[CABModel, dict]:
    """``(CABModel, params)`` from ``init``: ``"truth"`` (the CAB quantities of the mock's
    smooth lens at the true image positions, the true source), a :class:`FitResult` (of the
    fitted macro lens at the fitted image positions, its source: the paper's advice), or a
    ``(CABModel, params)`` pair given as is. Lens light: a :class:`FitResult` passes on its
    fitted lens light (``lens_light="auto"``); otherwise see
    :func:`lens_light_components`."""
    model, params = _cab_init(mock, init)
    if isinstance(init, FitResult) and init.model.n_lens_light and lens_light == "auto":
        ll = {k: jnp.asarray(v) for k, v in init.params.items() if k.startswith("lens_light_")}
        return dataclasses.replace(model, n_lens_light=init.model.n_lens_light), {
            **params, **ll}
    if isinstance(init, tuple) and lens_light == "auto":
        return model, params
    comps = lens_light_components(mock, lens_light)
    if comps is None:
        return model, params
    return with_lens_light(model, params, comps)


def _start_lens(mock, init):
    """``(lens, x_images, y_images)`` the CAB starts from: the smooth true lens at the true
    images (``init="truth"``) or a macromodel fit's lens at its fitted images; None for a
    ``(CABModel, params)`` start."""
    if isinstance(init, FitResult):
        return init.lens, jnp.asarray(init.params["ps_x"]), jnp.asarray(init.params["ps_y"])
    if isinstance(init, str) and init == "truth":
        return mock.smooth_lens, mock.truth.x_images, mock.truth.y_images
    return None


def _cab_init(mock: Mock, init) -> tuple[CABModel, dict]:
    if isinstance(init, str):
        if init != "truth":
            raise ValueError(f"init must be 'truth', a FitResult or (CABModel, params), "
                             f"got {init!r}")
        m = mock.truth.lens_params.macro
        return cab_model_from_lens(*_start_lens(mock, init), _truth_source(mock),
                                   center=(m.center_x, m.center_y))
    if isinstance(init, FitResult):
        p = {k: jnp.asarray(v) for k, v in init.params.items()}
        src = {k: p[k] for k in ("source_center", "R_sersic", "n_sersic", "e_source",
                                 "beta_shapelets")}
        c = p["center_lens"]
        return cab_model_from_lens(*_start_lens(mock, init), src, n_max=init.model.n_max,
                                   center=(float(c[0]), float(c[1])))
    if isinstance(init, tuple) and len(init) == 2 and isinstance(init[0], CABModel):
        return init[0], dict(init[1])
    raise ValueError(f"init must be 'truth', a FitResult or (CABModel, params), got {init!r}")


def fit_cab(
    mock_or_data,
    n_realizations: int = 30,
    init="truth",
    seed: int = 0,
    *,
    n_starts: int = 1,
    max_steps: int = 300,
    images=None,
    sample: bool | str = False,
    sample_options: dict | None = None,
    sigma_s: float = DEFAULT_SIGMA_S,
    c: float | None = None,
    lens_light="auto",
    exclude=None,
    n_max: int | None = None,
    **minimise_options: Any,
) -> CABResult:
    """CAB fits of ``n_realizations`` noise realisations of the mock's noiseless model
    (paper §3.2.3), all realisations (and starts) in one vmapped, compiled BFGS call.

    ``init``: see :func:`cab_init`. ``images``: the realisations to fit ``(N_s, ny, nx)``
    instead of new ones (e.g. the noiseless model, for tests); by default
    ``mock.noise_realizations(n_realizations, key)`` with a key from ``seed``. ``sample``:
    NUTS (``sample_options``: :func:`~jaxcab.fit.sample.sample_posterior`) on the first
    converged realisation for Sigma_MCMC, then the budget of
    :func:`~jaxcab.fit.sample.cab_uncertainty` with ``sigma_s`` and ``c``;
    ``sample="laplace"``: the Fisher covariance of the flux ratios at that realisation's best
    fit instead of Sigma_MCMC (:func:`~jaxcab.fit.fisher.fisher_forecast`; seconds, not
    minutes; where the Fisher matrix cannot be inverted, the empirical fallback). ``sigma_s``
    and ``c`` default to the
    paper's baseline 0.030 and c = sqrt(0.24) sigma_s; re-estimate them with high-SNR mocks of
    your set-up). ``lens_light``: see :func:`cab_init` (one global lens light, evaluated in
    every cutout). ``exclude``: pixels left out of the likelihood, None (all cutout pixels,
    the paper's), a boolean frame mask, or ``"far_side"``: in each cutout the pixels beyond a
    critical curve of the lens the CAB starts from (the truth's smooth lens, or the
    macromodel of a :class:`FitResult`; :mod:`jaxcab.fit.far_side`). ``excluded_pixels`` of
    the result counts them. ``n_max``: the source's shapelet order, None for the start's (the
    macromodel fit's, else the paper's 5; a higher order is one of the variants of
    :func:`~jaxcab.fit.robustness.cab_robustness_check`). Other keywords go to
    :func:`~jaxcab.fit.optimise.minimise`.
    """
    if sample not in (False, True, "laplace"):
        raise ValueError(f"sample must be False, True (NUTS) or 'laplace', got {sample!r}")
    if images is None:
        if n_realizations < 1:
            raise ValueError(f"n_realizations must be >= 1, got {n_realizations}")
        if isinstance(mock_or_data, Observation):
            # real data (paper §3.2.3 footnote): resample the residuals of the macro fit
            if not isinstance(init, FitResult):
                raise ValueError(
                    "fit_cab on an Observation draws its noise realisations from the "
                    "residuals of an acceptable fit: pass init=<FitResult of fit_macromodel> "
                    "or the data sets as images="
                )
            _, problem0, data0 = _problem_and_data(mock_or_data)
            images = residual_realizations(
                jax.random.PRNGKey(seed), problem0, data0, init.model, init.params,
                n_realizations).images
        else:
            images = mock_or_data.noise_realizations(n_realizations, jax.random.PRNGKey(seed))
    images = np.asarray(images, dtype=float)
    if images.ndim == 2:
        images = images[None]
    mock, problem, data = _problem_and_data(mock_or_data, images)
    setup, params0 = cab_init(mock, init, lens_light)
    if n_max is not None:
        setup = dataclasses.replace(setup, n_max=n_max)
    n_excluded = 0
    if exclude is not None:
        n_before = int(np.sum(np.asarray(problem.mask)))
        problem = exclude_pixels(problem, _excluded(mock, init, exclude))
        n_excluded = n_before - int(np.sum(np.asarray(problem.mask)))
        data = _make_data(mock, problem, images)
    opt = minimise(setup, problem, data, params0, n_starts=n_starts,
                   key=jax.random.PRNGKey(seed), max_steps=max_steps, **minimise_options)
    params = jax.vmap(setup.space.to_constrained)(jnp.asarray(opt.u_best))
    per = np.asarray(log_flux_ratios(cab_magnifications(params)))
    ok = opt.converged_best & np.all(np.isfinite(per), axis=1)
    est = geometric_median(per[ok]) if np.any(ok) else np.full(6, np.nan)
    result = CABResult(
        model=setup, init=_np(params0), params=_np(params), per_realization=per,
        log_flux_ratios=np.asarray(est), converged=ok, losses=opt.loss, steps=opt.num_steps,
        best=opt.best, loss_start=opt.loss_start, compile_s=opt.compile_s, run_s=opt.run_s,
        whiten=opt.whiten, excluded_pixels=n_excluded,
    )
    if not sample:
        return result
    if not np.any(ok):
        raise ValueError("no realisation converged: nothing to sample from (see converged)")
    k = int(np.flatnonzero(ok)[0])
    data_k = _make_data(mock, problem, images[k])
    params_k = {name: v[k] for name, v in result.params.items()}
    post = None
    if sample == "laplace":
        budget = _laplace_budget(problem, data_k, setup, params_k, per[ok], sigma_s, c)
    else:
        post = sample_posterior(setup, problem, data_k, params_k,
                                **_sample_kwargs(setup, params0, seed, sample_options))
        budget = cab_uncertainty(per[ok], post.covariance, sigma_s=sigma_s, c=c)
    return dataclasses.replace(
        result, covariance=budget.covariance, sigma=budget.sigma, sigma_stat=budget.sigma_stat,
        sigma_sys=budget.sigma_sys, stat_kind=budget.stat_kind, sigma_s=budget.sigma_s,
        c=budget.c, posterior=post, sampled_realization=k)


def _excluded(mock, init, exclude) -> np.ndarray:
    """The frame mask of ``fit_cab(exclude=...)``."""
    if isinstance(exclude, str):
        if exclude != "far_side":
            raise ValueError(f"exclude must be None, 'far_side' or a boolean frame mask, got "
                             f"{exclude!r}")
        from jaxcab.fit.far_side import far_side_mask

        start = _start_lens(mock, init)
        if start is None:
            raise ValueError("exclude='far_side' places the critical curves with the lens the "
                             "CAB starts from: init='truth' or a FitResult (or pass the mask)")
        return far_side_mask(mock.frame, mock.cutouts, *start)
    return np.asarray(exclude)


def _laplace_budget(problem, data_k, setup, params_k, per_ok, sigma_s, c):
    """cab_uncertainty with the Fisher covariance at one realisation's best fit as
    Sigma_MCMC ("laplace"); the empirical fallback where the Fisher matrix is singular."""
    from jaxcab.fit.fisher import fisher_forecast

    try:
        fc = fisher_forecast((problem, data_k), (setup, params_k), "cab")
        cov = np.asarray(fc.log_flux_ratio_covariance)
    except (ValueError, np.linalg.LinAlgError):
        cov = None
    if cov is not None and not np.all(np.isfinite(cov)):
        cov = None
    budget = cab_uncertainty(per_ok, cov, sigma_s=sigma_s, c=c)
    return dataclasses.replace(budget, stat_kind="laplace" if budget.stat_kind == "mcmc"
                               else budget.stat_kind)
