"""Fit a mock, store the fit, and report it: the flux-ratio table (predicted vs true, sigma,
delta F, anomaly flag) and the figures (fit panels, flux-ratio corner). Shared by
``jaxcab fit``, ``jaxcab report`` and ``jaxcab demo``.

A result folder holds ``mock.npz`` (:meth:`~jaxcab.mocks.Mock.save`) and one
``fit_<method>.npz`` per method (``fit_epl_shear.npz``, ``fit_epl_shear_multipoles.npz``,
``fit_cab.npz``: the names of :mod:`jaxcab.vocabulary`; the ``fit_macro.npz`` and
``fit_macro_multipoles.npz`` of older folders are read too, with a deprecation warning)
(:func:`~jaxcab.fit.storage.save_result`, with the
:class:`~jaxcab.plots.fit.FitView` of the fit under ``extra``); :func:`write_report` reads
any number of such folders and writes ``flux_ratios.txt`` and the figures into each.

Table (paper Eq. prediction_errors): ``F_true`` the flux ratios of the smooth lens (what a
lens model should predict), ``F_obs`` the observed ones (with the subhalo; equal
otherwise), ``F_pred`` the method's estimate, ``sigma`` its uncertainty (macromodel: the
half-width of the central 50% credible interval of the NUTS draws; CAB: sqrt of the
diagonal of Sigma_stat + Sigma_sys), ``dF = F_pred - F_true``, ``deltaF = dF /
sqrt(sigma² + sigma_meas²)`` and the anomaly test of the observed flux ratio against the
prediction, ``deltaF_obs = (F_pred - F_obs) / sqrt(sigma² + sigma_meas²)``, flagged at
3 and 5 (:func:`jaxcab.stats.anomaly_flags`). Without sampling (``sigma`` unknown) sigma
is taken as 0 and the row says so (``sigma`` shown as ``n/a``).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from jaxcab._atomic import save_figure, write_text_atomic
from jaxcab.fit.cab import fit_cab
from jaxcab.fit.macro import fit_macromodel
from jaxcab.fit.results import CABResult, FitResult, NotConvergedError, method_of
from jaxcab.fit.storage import load_result, save_result
from jaxcab.fit.uncertainty import macro_laplace
from jaxcab.mocks.mock import Mock
from jaxcab.stats import PAIR_LABELS, SIGMA_MEAS, anomaly_flags, normalized_errors
from jaxcab.vocabulary import (
    MACRO_METHODS,
    METHOD_LABELS,
    METHODS,
    OLD_METHODS,
    deprecated,
    macro_init_name,
    method_name,
)

METHOD_COLORS = {"epl_shear": "k", "epl_shear_multipoles": "tab:blue", "cab": "tab:red"}


def fit_file(folder: str | Path, method: str) -> Path:
    """``folder/fit_<method>.npz``: where :func:`save_fit` stores a fit by ``method``."""
    return Path(folder) / f"fit_{method}.npz"


def find_fit_file(folder: str | Path, method: str) -> Path | None:
    """The fit by ``method`` stored in ``folder``: :func:`fit_file`, else the file of the old
    method name (``fit_macro.npz`` for ``"epl_shear"``; a deprecation warning), else None."""
    path = fit_file(folder, method)
    if path.is_file():
        return path
    for old, new in OLD_METHODS.items():
        if new == method and fit_file(folder, old).is_file():
            deprecated(fit_file(folder, old).name, path.name, "fit file name", stacklevel=2)
            return fit_file(folder, old)
    return None


def laplace_sigma(mock: Mock, result: FitResult) -> FitResult:
    """``result`` with the Laplace (Fisher at the best fit) flux-ratio covariance: ``sigma`` =
    the half-width of the central 50% interval of that Gaussian (0.6745 std, the paper's
    macromodel convention), ``sigma_std`` = its std (one Laplace path:
    :func:`~jaxcab.fit.uncertainty.macro_laplace`)."""
    cov, sigma, std = macro_laplace(mock, result)
    return dataclasses.replace(result, covariance=cov, sigma=sigma, sigma_std=std)


def run_fit(mock: Mock, method: str, *, seed: int = 0, macro_init: str = "truth",
            cab_init: FitResult | str | None = "epl_shear", n_realizations: int = 30,
            sample: bool = True, nuts=None, n_starts: int = 4,
            max_steps: int = 300, macro_sigma: str = "nuts", cab_sigma: str = "nuts",
            n_max: int = 5, cab_exclude: str | None = None,
            log: Callable[[str], None] = print):
    """Fit ``mock`` by ``method`` (one of :data:`METHODS`); returns ``(result, view, info)``.

    ``method``: ``"epl_shear"``, ``"epl_shear_multipoles"`` or ``"cab"``
    (:mod:`jaxcab.vocabulary`; the old ``"macro"``, ``"macro_multipoles"`` are read with a
    deprecation warning). Macromodels start from ``macro_init`` (``"truth"``, or
    ``"generic"`` for the data-only guess of :func:`~jaxcab.fit.fit_macromodel`). CAB starts
    from ``cab_init``: a macromodel :class:`FitResult` (the paper's advice), ``"truth"``, or
    the name of a macromodel to fit first from ``macro_init`` (``"epl_shear"``, the default,
    also None, or ``"epl_shear_multipoles"``). The CAB noise realisations are drawn here (the
    key of ``seed``, as ``fit_cab`` would) so the view shows the realisation that was
    sampled. ``nuts``: the sampler options when ``sample`` (a
    :class:`~jaxcab.fit.sample.NUTSOptions` or a dict of its fields: ``num_warmup``,
    ``num_samples``, ``chunk_size``, ...).
    ``macro_sigma``: with ``sample``, the macromodel's sigma from ``"nuts"`` (the default, the
    paper's MCMC: the 50% half-width of the posterior draws) or ``"laplace"``
    (:func:`laplace_sigma`: the Fisher matrix at the best fit, no sampling). ``cab_sigma``:
    with ``sample``, CAB's Sigma_MCMC from ``"nuts"`` (the paper's) or ``"laplace"``
    (``fit_cab(sample="laplace")``). ``n_max``: the source's shapelet order (both methods;
    a CAB fitted first from ``macro_init`` uses it too). ``cab_exclude``: ``fit_cab``'s
    ``exclude`` (None or ``"far_side"``).
    """
    from jaxcab.plots.fit import fit_view

    for name, v in (("macro_sigma", macro_sigma), ("cab_sigma", cab_sigma)):
        if v not in ("laplace", "nuts"):
            raise ValueError(f"{name} must be 'laplace' or 'nuts', got {v!r}")

    method = method_name(method, stacklevel=2)
    macro_init = macro_init_name(macro_init, stacklevel=2)
    if cab_exclude not in (None, "far_side"):
        raise ValueError(f"cab_exclude must be None or 'far_side', got {cab_exclude!r}")
    if cab_init is None:
        cab_init = "epl_shear"
    elif isinstance(cab_init, str) and cab_init != "truth":
        cab_init = method_name(cab_init, MACRO_METHODS, what="cab_init", stacklevel=2)
    elif not isinstance(cab_init, FitResult | str):
        raise TypeError(f"cab_init must be a FitResult, 'truth' or one of {MACRO_METHODS}, "
                        f"got {type(cab_init).__name__}")
    info = {"method": method, "seed": int(seed), "sample": bool(sample),
            "macro_init": macro_init, "n_max": int(n_max)}
    t0 = time.perf_counter()
    if method in MACRO_METHODS:
        nuts_macro = sample and macro_sigma == "nuts"
        result = fit_macromodel(mock, method, seed=seed, init=macro_init, n_starts=n_starts,
                                max_steps=max_steps, sample=nuts_macro, sample_options=nuts,
                                n_max=n_max)
        if sample and not nuts_macro:
            try:
                result = laplace_sigma(mock, result)
            except ValueError as err:  # singular Fisher matrix: say so, keep the fit
                log(f"      WARNING: no Laplace sigma ({str(err).splitlines()[0]})")
        info["macro_sigma"] = "nuts" if nuts_macro else "laplace" if sample else "none"
        view = fit_view(mock, result, method=METHOD_LABELS[method])
        log(f"      {METHOD_LABELS[method]}: converged {result.converged}, loss "
            f"{result.loss:.1f}, {time.perf_counter() - t0:.0f} s")
    else:
        if isinstance(cab_init, str) and cab_init in MACRO_METHODS:
            log(f"      CAB init: fitting {METHOD_LABELS[cab_init]} first (no sampling)")
            cab_init = fit_macromodel(mock, cab_init, seed=seed, init=macro_init,
                                      n_starts=n_starts, max_steps=max_steps, n_max=n_max)
        info["cab_init"] = cab_init if isinstance(cab_init, str) else method_of(cab_init.model)
        info["cab_exclude"] = cab_exclude or "none"
        info["cab_sigma"] = cab_sigma if sample else "none"
        images = np.asarray(mock.noise_realizations(n_realizations, jax.random.PRNGKey(seed)))
        kw = dict(init=cab_init, seed=seed, images=images, max_steps=max_steps, n_max=n_max,
                  exclude=cab_exclude)
        try:
            cab_sample = "laplace" if sample and cab_sigma == "laplace" else sample
            result = fit_cab(mock, n_realizations, sample=cab_sample, sample_options=nuts, **kw)
        except NotConvergedError as err:  # nothing converged to sample from: keep the fits
            log(f"      WARNING: {err}; CAB kept without sigma")
            info["sample"] = False
            result = fit_cab(mock, n_realizations, **kw)
        ok = np.flatnonzero(result.converged)
        k = (result.sampled_realization if result.sampled_realization is not None
             else int(ok[0]) if ok.size else 0)
        view = fit_view(mock, result, image=images[k], realization=k, method="CAB")
        log(f"      CAB: {result.n_converged}/{n_realizations} realisations converged, "
            f"{time.perf_counter() - t0:.0f} s")
    info["wall_s"] = time.perf_counter() - t0
    return result, view, info


def save_fit(folder: str | Path, method: str, result, view, info: dict) -> Path:
    """Store a fit of :func:`run_fit` as ``folder/fit_<method>.npz`` (:func:`fit_file`)."""
    method = method_name(method, stacklevel=2)
    extra = {f"view.{k}": v for k, v in view.to_arrays().items()}
    return save_result(fit_file(folder, method), result, extra=extra,
                       info={**info, "method": method, "view": view.meta()})


def _current_info(info: dict) -> dict:
    """``info`` of a fit file with the method names of files written before
    :mod:`jaxcab.vocabulary` ("macro", "macro_multipoles") mapped to today's."""
    out = dict(info)
    for key in ("method", "cab_init"):
        if out.get(key) in OLD_METHODS:
            deprecated(out[key], OLD_METHODS[out[key]], f"the fit file's {key}", stacklevel=3)
            out[key] = OLD_METHODS[out[key]]
    return out


def load_fit(path: str | Path):
    """``(result, view, info)`` of a file written by :func:`save_fit` (the method names in
    ``info`` of older files mapped to today's)."""
    from jaxcab.plots.fit import FitView

    result, extra, info = load_result(path)
    info = _current_info(info)
    arrays = {k[len("view."):]: v for k, v in extra.items() if k.startswith("view.")}
    view = FitView.from_parts(arrays, info["view"]) if arrays else None
    return result, view, info


# ------------------------------------------------------------------------------ the table
@dataclasses.dataclass(frozen=True)
class Row:
    """One line of the flux-ratio table (see the module docstring)."""

    case: str
    method: str
    pair: str
    f_true: float
    f_obs: float
    f_pred: float
    sigma: float | None
    d_f: float
    delta_f: float
    delta_f_obs: float
    flag: str


def prediction(result) -> tuple[np.ndarray, np.ndarray | None]:
    """``(F_pred (6,), covariance (6, 6) or None)`` of a fit. For the macromodel the
    covariance is diagonal with the paper's sigma (50% half-width) on it, for CAB the
    budget Sigma_stat + Sigma_sys."""
    pred = np.asarray(result.log_flux_ratios, dtype=float)
    if result.sigma is None:
        return pred, None
    if isinstance(result, CABResult):
        return pred, np.asarray(result.covariance, dtype=float)
    return pred, np.diag(np.asarray(result.sigma, dtype=float) ** 2)


def table_rows(mock: Mock, method: str, result, *, sigma_meas: float = SIGMA_MEAS) -> list[Row]:
    """The six rows of one fit of ``mock`` by ``method`` (:data:`METHODS`)."""
    method = method_name(method, stacklevel=2)
    pred, cov = prediction(result)
    cov0 = np.zeros((6, 6)) if cov is None else cov
    t = mock.truth
    d_f, delta = normalized_errors(pred, cov0, t.log_flux_ratios, sigma_meas)
    _, delta_obs = normalized_errors(pred, cov0, t.observed_log_flux_ratios, sigma_meas)
    flags = anomaly_flags(delta_obs)
    rows = []
    for k, pair in enumerate(PAIR_LABELS):
        flag = "ANOMALY >5" if flags[5.0][k] else "anomaly >3" if flags[3.0][k] else ""
        rows.append(Row(mock.case, method, pair, float(t.log_flux_ratios[k]),
                        float(t.observed_log_flux_ratios[k]), float(pred[k]),
                        None if cov is None else float(np.sqrt(cov[k, k])), float(d_f[k]),
                        float(delta[k]), float(delta_obs[k]), flag))
    return rows


HEADER = (f"{'case':<11} {'method':<24} {'pair':<4} {'F_true':>8} {'F_obs':>8} {'F_pred':>8} "
          f"{'sigma':>7} {'dF':>8} {'deltaF':>7} {'dF_obs':>7}  flag")


def format_rows(rows: list[Row]) -> list[str]:
    """Text lines of the table (the header first)."""
    lines = [HEADER, "-" * len(HEADER)]
    for r in rows:
        sig = "n/a" if r.sigma is None else f"{r.sigma:.4f}"
        lines.append(f"{r.case:<11} {METHOD_LABELS.get(r.method, r.method):<24} {r.pair:<4} "
                     f"{r.f_true:8.4f} {r.f_obs:8.4f} {r.f_pred:8.4f} {sig:>7} {r.d_f:8.4f} "
                     f"{r.delta_f:7.2f} {r.delta_f_obs:7.2f}  {r.flag}")
    return lines


# ---------------------------------------------------------------------------- the figures
def write_figures(folder: str | Path, mock: Mock, fits: dict, *, dpi: int = 110) -> list[Path]:
    """``fit_<method>.png`` per fit with a view and ``flux_ratio_corner.png`` (all methods)
    in ``folder``; ``fits``: method -> ``(result, view, info)``. Returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxcab.plots.corner import FluxRatioSet, plot_flux_ratio_corner
    from jaxcab.plots.fit import plot_fit

    folder = Path(folder)
    name = f"{mock.case}, {mock.truth.configuration}, SNR_arc = {mock.snr_arc:.0f}"
    paths = []
    for method, (_, view, _) in fits.items():
        if view is None:
            continue
        fig = plot_fit(view, title=name)
        paths.append(folder / f"fit_{method}.png")
        save_figure(fig, paths[-1], dpi=dpi)
        plt.close(fig)
    sets = []
    for method, (res, _, _) in fits.items():
        label, color = METHOD_LABELS[method], METHOD_COLORS[method]
        if isinstance(res, CABResult):
            ok = res.converged & np.all(np.isfinite(res.per_realization), axis=1)
            pts = res.per_realization[ok]
            if res.covariance is not None:
                sets.append(FluxRatioSet(label + " (Gaussian; dots: realisations)", color,
                                         mean=res.log_flux_ratios, covariance=res.covariance,
                                         points=pts))
            elif len(pts):
                sets.append(FluxRatioSet(label + " realisations (no sigma)", color,
                                         points=pts))
            else:
                finite = np.all(np.isfinite(res.per_realization), axis=1)
                if np.any(finite):
                    sets.append(FluxRatioSet(label + " realisations (NOT converged)", color,
                                             points=res.per_realization[finite]))
        elif res.posterior is not None:
            sets.append(FluxRatioSet(label + " posterior", color,
                                     samples=res.posterior.log_flux_ratios))
        elif res.covariance is not None:
            sets.append(FluxRatioSet(label + " (Laplace Gaussian)", color,
                                     mean=res.log_flux_ratios, covariance=res.covariance))
        else:
            sets.append(FluxRatioSet(label + " best fit (no posterior)", color,
                                     points=np.asarray(res.log_flux_ratios)[None]))
    if sets:
        fig = plot_flux_ratio_corner(sets, mock.truth.log_flux_ratios,
                                     observed=mock.truth.observed_log_flux_ratios, title=name)
        paths.append(folder / "flux_ratio_corner.png")
        save_figure(fig, paths[-1], dpi=dpi)
        plt.close(fig)
    return paths


def load_folder(folder: str | Path) -> tuple[Mock, dict]:
    """``(mock, fits)`` of a result folder; ``fits``: method -> ``(result, view, info)``."""
    folder = Path(folder)
    if not (folder / "mock.npz").is_file():
        raise ValueError(f"{folder} is not a result folder (no mock.npz)")
    mock = Mock.load(folder / "mock.npz")
    files = {m: find_fit_file(folder, m) for m in METHODS}
    fits = {m: load_fit(p) for m, p in files.items() if p is not None}
    if not fits:
        raise ValueError(f"{folder} holds no fit_<method>.npz (methods: {METHODS})")
    return mock, fits


def _init_note(method: str, info: dict) -> str:
    if info.get("cab_init") == "truth":
        return "note: CAB was started at the true CAB quantities (init='truth')"
    if info.get("macro_init") != "truth":
        return ""
    if method == "cab":
        start = METHOD_LABELS.get(info.get("cab_init"), "EPL + shear")
        return f"note: CAB was started from an {start} fit that began at the true lens"
    return f"note: {METHOD_LABELS[method]} was started at the true lens (init='truth')"


def write_report(folders, *, log: Callable[[str], None] = print, figures: bool = True,
                 table_path: str | Path | None = None) -> list[Row]:
    """The table of every fit in ``folders`` (printed, and written to each folder's
    ``flux_ratios.txt`` and to ``table_path`` if given) and the figures. Returns the rows."""
    all_rows = []
    for folder in folders:
        mock, fits = load_folder(folder)
        rows = [r for m, (res, _, _) in fits.items() for r in table_rows(mock, m, res)]
        notes = [_init_note(m, info) for m, (_, _, info) in fits.items()]
        notes = [n for n in notes if n]
        notes += [f"note: CAB: {res.n_converged}/{res.converged.size} noise realisations "
                  f"converged" + (" (no estimate: F_pred is NaN)" if res.n_converged == 0 else "")
                  for res, _, _ in fits.values() if isinstance(res, CABResult)]
        notes += [f"note: {METHOD_LABELS[m]} has no sigma (fitted without --sample): deltaF "
                  f"uses sigma_meas only" for m, (res, _, _) in fits.items() if res.sigma is None]
        text = format_rows(rows) + notes
        write_text_atomic(Path(folder) / "flux_ratios.txt", "\n".join(text) + "\n")
        if figures:
            for p in write_figures(folder, mock, fits):
                log(f"      wrote {p}")
        all_rows += rows
    lines = format_rows(all_rows)
    for line in lines:
        log(line)
    if table_path is not None:
        write_text_atomic(table_path, "\n".join(lines) + "\n")
    return all_rows
