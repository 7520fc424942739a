"""The task function run on a Dask worker: build the mock, run the fits, return plain numbers.

:func:`run_task` takes a task as a plain dict (:meth:`~jaxcab.campaign.spec.Task.to_dict`) and
returns a JSON-ready dict (lists and floats only), the record that the store keeps:

- provenance: ``id``, ``group``, ``case``, ``configuration`` (drawn) and
  ``requested_configuration``, ``seed``, ``p_min`` (achieved) and ``p_min_target``, ``snr_arc``,
  the instrument ``settings`` (cutout size, PSF, pixel size, supersampling, ...);
- truth: ``F_true`` (6,) smooth-lens log flux ratios (what a smooth model should predict),
  ``F_obs`` (6,) with the subhalo, the EPL ``t``, ``gamma_ext``, ``q``, multipole ``a4``;
- ``fits[method]`` for each method: ``F_pred`` (6,), ``cov`` (6, 6) or None, ``sigma`` (6,) or
  None, ``sigma_kind``, ``converged``, timings; CAB also ``n_converged``,
  ``n_realizations``, ``per_realization`` (N_s, 6), ``init``, ``loss`` (N_s,: the best
  -log L + prior of each realisation, ~chi²/2), ``loss_start``, ``n_pixels``;
- ``timings``: ``mock_s``, ``total_s``, per fit ``time_s``.

Uncertainties. ``sample = true``: the paper's (NUTS; macromodel sigma = half-width of the
central 50% interval, CAB Sigma_stat + Sigma_sys). ``sample = "laplace"``: CAB as the paper's
but with the Fisher covariance at one realisation's best fit for Sigma_MCMC
(``fit_cab(sample="laplace")``), macromodel as ``false``. ``sample = false`` (cheap): macromodel
covariance = Fisher (Laplace) forecast at the best fit (``fit_macromodel(sample="laplace")``,
the mock's noiseless model as expected data); CAB Sigma_stat = the
empirical covariance of the converged realisations / their number (the standard error of
their mean; the paper's Sigma_MCMC / N_s counterpart) + Sigma_sys(sigma_s, c) of the spec.

What the fits see. By default the :class:`~jaxcab.mocks.Mock`. With ``cab_images =
"residuals"`` or ``blind = true`` an :class:`~jaxcab.observation.Observation` of it (data,
instrument, image positions, cutouts): the macromodels' Laplace covariance is then taken on
the data, and the CAB's N_s data sets are resampled residuals of a fit of the one image (the
paper's recipe for real data): of the starting macromodel (``cab_resample = "macro"``, the
default) or of the CAB's own fit (``"cab"``). ``blind = true`` drops the truth from that
Observation, so that any use of it raises; the truth enters the record only after the fits.
"""

from __future__ import annotations

import time
import traceback as _tb

import numpy as np

from jaxcab._runtime import enable_compilation_cache
from jaxcab.campaign.spec import FIT_DEFAULTS, Task
from jaxcab.fit.sample import NUTSOptions
from jaxcab.observation import Observation


def _sigma(cov, sigma=None):
    if sigma is not None:
        return np.asarray(sigma).tolist()
    if cov is None:
        return None
    return np.sqrt(np.clip(np.diag(np.asarray(cov)), 0, None)).tolist()


def _nuts_options(fit: dict):
    """The task's ``sample_options`` table as :class:`~jaxcab.fit.sample.NUTSOptions`."""
    return NUTSOptions.of(fit["sample_options"], what="fit.sample_options")


def _macro(mock, model: str, seed: int, fit: dict) -> tuple[dict, object]:
    from jaxcab.fit.macro import fit_macromodel

    t0 = time.perf_counter()
    # NUTS with sample = true; otherwise the Laplace (Fisher) covariance at the best fit
    nuts = fit["sample"] is True
    r = fit_macromodel(mock, model, seed, init=fit["macro_init"], n_starts=fit["macro_starts"],
                       max_steps=fit["max_steps"], sample=True if nuts else "laplace",
                       sample_options=_nuts_options(fit),
                       screen_steps=fit["macro_screen"] or None)
    sigma = r.sigma if nuts else None
    if nuts:
        cov, kind = r.covariance.tolist(), "nuts_half_width_50"
    elif r.covariance is None:
        cov, kind = None, f"none ({r.search['laplace_error']})"
    else:
        cov, kind = r.covariance.tolist(), "fisher"
    out = {"F_pred": r.log_flux_ratios.tolist(), "cov": cov, "sigma": _sigma(cov, sigma),
           "sigma_kind": kind, "converged": bool(r.converged), "loss": float(r.loss),
           "derived": r.derived, "compile_s": r.compile_s, "run_s": r.run_s,
           "time_s": time.perf_counter() - t0}
    return out, r


def cab_images(mock, fit: dict, seed: int) -> np.ndarray | None:
    """The frames a task's CAB fit is made on ``(N_s, ny, nx)``: the mock's noiseless model
    (``cab_images = "noiseless"``) or ``n_realizations`` noise realisations drawn with the
    task's ``seed`` (``fit_cab``'s own draw), so a script can refit the same images; None for
    ``"residuals"`` (``fit_cab`` on the Observation resamples its start fit's residuals)."""
    import jax

    fit = {**FIT_DEFAULTS, **fit}
    if fit["cab_images"] == "residuals":
        return None
    if fit["cab_images"] == "noiseless":
        return np.asarray(mock.model)[None]
    return np.asarray(mock.noise_realizations(fit["n_realizations"], jax.random.PRNGKey(seed)))


def fit_source(mock, fit: dict):
    """What a task's fits are given: the mock, or (``cab_images = "residuals"`` or ``blind``)
    its :class:`~jaxcab.observation.Observation`, without the truth when ``blind``."""
    fit = {**FIT_DEFAULTS, **fit}
    if fit["blind"] or fit["cab_images"] == "residuals":
        return Observation.from_mock(mock, keep_truth=not fit["blind"])
    return mock


def _cab(mock, init, init_name: str, seed: int, fit: dict) -> dict:
    import jax

    from jaxcab.fit import fit_cab, with_cutout_size
    from jaxcab.fit.optimise import LeastSquaresOptions, solver_options

    sigma_s = float(fit["sigma_s"])
    c = float(np.sqrt(fit["pcc"])) * sigma_s
    t0 = time.perf_counter()
    size = fit["cab_cutout_size"]
    if size:
        mock = with_cutout_size(mock, size)
    source = fit_source(mock, fit)
    r = fit_cab(source, fit["n_realizations"], init, seed, n_starts=fit["cab_starts"],
                sample=fit["sample"], images=cab_images(mock, fit, seed),
                sample_options=_nuts_options(fit), sigma_s=sigma_s, c=c,
                exclude=None if fit["cab_exclude"] == "none" else fit["cab_exclude"],
                n_max=fit["cab_n_max"], cab=fit["cab_deflector"], certify=fit["certify"],
                sersic_core=fit["cab_sersic_core"], resample=fit["cab_resample"],
                solver=solver_options(fit["solver"], max_steps=fit["max_steps"],
                                      polish=None if fit["polish"] == "none"
                                      else LeastSquaresOptions(method=fit["polish"])))
    ok = np.asarray(r.converged)
    if fit["sample"]:
        prefix = "" if fit["sample"] == "laplace" else "nuts_"
        cov, kind = r.covariance.tolist(), f"{prefix}{r.stat_kind}+sys"
    elif (emp := r.empirical_covariance(sigma_s, c)) is not None:
        cov, kind = emp.tolist(), "empirical+sys"
    else:
        cov, kind = None, "none (fewer than 2 converged realisations)"
    return {"F_pred": r.log_flux_ratios.tolist(), "cov": cov, "sigma": _sigma(cov),
            "sigma_kind": kind, "converged": bool(ok.any()), "n_converged": int(ok.sum()),
            "n_realizations": int(ok.size), "per_realization": r.per_realization.tolist(),
            "loss": np.min(r.losses, axis=1).tolist(), "loss_start": float(r.loss_start),
            "n_pixels": sum(c.ny * c.nx for c in mock.cutouts) - r.excluded_pixels,
            "excluded_pixels": r.excluded_pixels, "n_max": r.model.n_max,
            "cutout_sides": [[cut.ny, cut.nx] for cut in mock.cutouts],
            "init": init_name, "compile_s": r.compile_s, "run_s": r.run_s,
            "grad_norm": _list(r.grad_norm), "hess_min": _list(r.hess_min),
            "hess_max": _list(r.hess_max), "certified": _list(r.certified),
            "deflector": r.model.deflector, "solver": fit["solver"], "polish": fit["polish"],
            "images": fit["cab_images"], "resample": fit["cab_resample"],
            "sersic_core": r.model.sersic_core,
            "magnifications": np.asarray(jax.vmap(r.model.magnifications)(
                {k: np.asarray(v) for k, v in r.params.items()})).tolist(),
            "time_s": time.perf_counter() - t0}


def _list(v):
    return None if v is None else np.asarray(v).tolist()


def _truth_record(mock) -> dict:
    t = mock.truth
    m = t.lens_params.macro
    mp = t.lens_params.multipoles
    keys = ("theta_E", "n_pix", "pixel_scale", "psf_sigma", "cutout_size", "supersampling",
            "source_size_scale", "source")
    return {
        "configuration": t.configuration, "p_min": float(mock.p_min),
        "snr_arc": float(mock.snr_arc), "p_tot": np.asarray(t.p_tot).tolist(),
        "F_true": np.asarray(t.log_flux_ratios).tolist(),
        "F_obs": np.asarray(t.observed_log_flux_ratios).tolist(),
        "t": float(m.t), "q": float(m.q), "gamma_ext": float(m.gamma_ext),
        "a4": None if mp is None else float(mp.a4),
        "mu_true": np.asarray(t.point_magnification).tolist(),
        "lambda_tan_true": np.asarray(t.curved_arc.lambda_tan).tolist(),
        "has_subhalo": t.subhalo is not None,
        "settings": {k: mock.settings.get(k) for k in keys},
    }


def run_task(task: dict) -> dict:
    """Run one task (a :meth:`Task.to_dict` dict); see the module docstring for the record.
    The methods run in the order of :data:`~jaxcab.campaign.spec.METHODS` (macromodels first,
    so that CAB can start from one of them)."""
    enable_compilation_cache()  # the workers share compiled fits of the same shapes

    t_start = time.perf_counter()
    tk = Task.from_dict(task)
    fit = {**FIT_DEFAULTS, **tk.fit}  # tasks of stores made before the late options lack them
    mock = tk.mock.build()
    mock_s = time.perf_counter() - t_start
    fits, macro = {}, {}
    source = fit_source(mock, fit)
    for method in fit["methods"]:
        if method == "cab":
            init = "truth" if fit["cab_init"] == "truth" else macro[fit["cab_init"]]
            fits["cab"] = _cab(mock, init, fit["cab_init"], tk.mock.seed, fit)
        else:
            fits[method], macro[method] = _macro(source, method, tk.mock.seed, fit)
    # the truth is read here, after the fits
    out = {"id": tk.id, "group": tk.group, "case": tk.mock.case, "seed": tk.mock.seed,
           "requested_configuration": tk.mock.configuration,
           "p_min_target": float(tk.mock.p_min), **_truth_record(mock), "fits": fits,
           "timings": {"mock_s": mock_s, "total_s": time.perf_counter() - t_start}}
    return out


def format_exception(err: BaseException, tb=None) -> tuple[str, str]:
    """``(one-line error, full traceback text)`` of an exception (``tb``: a traceback object
    as Dask's ``future.traceback()`` gives, default the exception's own)."""
    tb = err.__traceback__ if tb is None else tb
    text = "".join(_tb.format_exception(type(err), err, tb))
    return f"{type(err).__name__}: {err}", text
