"""The paper's chain as a user runs it: an image in, flux ratios out, no truth anywhere.

:func:`predict_flux_ratios` (paper §3.2): the macromodels fitted to the data (global search
from the image positions, polish, Laplace sigma), then the CAB started from one of them and
fitted to ``N_s`` residual resamplings of that fit (paper §3.2.3, footnote), certified, with
the budget Sigma_stat (Laplace) + Sigma_sys(sigma_s, c). A :class:`~jaxcab.mocks.Mock` is
first turned into the :class:`~jaxcab.observation.Observation` a user would have (its image,
instrument, cutouts and measured image positions; ``keep_truth=False``), so nothing in the
chain can read the truth: the comparison with it is the caller's, afterwards.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from jaxcab._checks import is_int
from jaxcab.fit.cab import fit_cab
from jaxcab.fit.macro import fit_macromodel
from jaxcab.fit.results import CABResult, FitResult
from jaxcab.fit.storage import load_result, save_result
from jaxcab.fit.uncertainty import DEFAULT_SIGMA_S
from jaxcab.mocks.mock import Mock
from jaxcab.observation import Observation
from jaxcab.vocabulary import MACRO_METHODS


@dataclasses.dataclass(frozen=True)
class Prediction:
    """Result of :func:`predict_flux_ratios`: ``macro`` (model name -> FitResult, in the
    order fitted), ``cab`` (the CABResult, None if ``n_realizations=0``), ``cab_from`` (the
    macromodel the CAB started from), ``wall_s`` (stage -> seconds; a stage loaded from
    ``out`` keeps the time it took when it ran)."""

    macro: dict[str, FitResult]
    cab: CABResult | None
    cab_from: str
    wall_s: dict[str, float]

    def log_flux_ratios(self) -> dict[str, np.ndarray]:
        """Predicted F_ij (6,) of every fit, keyed by macromodel name and ``"cab"``."""
        out = {k: np.asarray(r.log_flux_ratios) for k, r in self.macro.items()}
        if self.cab is not None:
            out["cab"] = np.asarray(self.cab.log_flux_ratios)
        return out

    def sigma(self) -> dict[str, np.ndarray | None]:
        """The 1-sigma of each F_ij (6,) (None where a fit has none), keyed as
        :meth:`log_flux_ratios`."""
        fits = {**self.macro, **({} if self.cab is None else {"cab": self.cab})}
        return {k: None if r.sigma is None else np.asarray(r.sigma) for k, r in fits.items()}


def predict_flux_ratios(
    data: Mock | Observation,
    *,
    macromodels: Sequence[str] = MACRO_METHODS,
    cab_from: str | None = None,
    n_realizations: int = 30,
    seed: int = 0,
    sigma_s: float = DEFAULT_SIGMA_S,
    c: float | None = None,
    exclude: str | None = None,
    macro_options: dict | None = None,
    cab_options: dict | None = None,
    out: str | Path | None = None,
    log: Callable[[str], None] | None = None,
) -> Prediction:
    """The macromodels ``macromodels`` (:data:`~jaxcab.vocabulary.MACRO_METHODS`) and the CAB
    of ``data`` (a Mock, used as its truth-stripped Observation, or an Observation), as the
    module docstring.

    The macromodels: :func:`~jaxcab.fit.fit_macromodel` with ``init="generic"`` and
    ``sample="laplace"`` (``macro_options``: its other keywords, e.g. ``n_starts``,
    ``lens_light``, ``satellite``, ``priors``, ``sigma_astro``). The CAB:
    :func:`~jaxcab.fit.fit_cab` from the ``cab_from`` fit (default the first macromodel) on
    ``n_realizations`` residual resamplings (``seed``), ``certify=True``,
    ``sample="laplace"``, ``sigma_s`` and ``c`` (the systematic budget: calibrate them for
    your set-up), ``exclude`` (None or ``"far_side"``: placed with that fitted macromodel);
    ``cab_options``: its other keywords (e.g. ``max_steps``, ``cab``). ``n_realizations=0``:
    macromodels only. ``out``: a folder where each finished fit is saved
    (``fit_<model>.npz``, ``fit_cab.npz``) and from which it is loaded on a rerun, so an
    interrupted chain keeps what it finished. ``log``: called with one line per stage.
    ``ValueError`` for an unknown model, a ``cab_from`` not among ``macromodels``, or
    ``n_realizations < 0``; ``TypeError`` unless ``data`` is a Mock or an Observation.
    """
    if isinstance(data, Mock):
        data = Observation.from_mock(data, keep_truth=False)
    elif not isinstance(data, Observation):
        raise TypeError(f"data must be a Mock or an Observation, got {type(data).__name__}")
    elif data.has_truth:
        data = dataclasses.replace(data, _truth=None)
    macromodels = tuple(macromodels)
    unknown = [m for m in macromodels if m not in MACRO_METHODS]
    if not macromodels or unknown:
        raise ValueError(f"macromodels must be a non-empty sequence of {MACRO_METHODS}, got "
                         f"{list(macromodels)}")
    cab_from = macromodels[0] if cab_from is None else cab_from
    if cab_from not in macromodels:
        raise ValueError(f"cab_from={cab_from!r} is not among the macromodels {macromodels}")
    if not is_int(n_realizations) or n_realizations < 0:
        raise ValueError(f"n_realizations must be an integer >= 0, got {n_realizations!r}")
    say = log or (lambda _line: None)
    folder = None if out is None else Path(out)
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    wall: dict[str, float] = {}
    macro: dict[str, FitResult] = {}
    for name in macromodels:
        macro[name], wall[name] = _stage(
            folder, f"fit_{name}", say,
            lambda name=name: fit_macromodel(data, name, seed, init="generic",
                                             sample="laplace", **(macro_options or {})))
    cab = None
    if n_realizations:
        cab, wall["cab"] = _stage(
            folder, "fit_cab", say,
            lambda: fit_cab(data, n_realizations, init=macro[cab_from], seed=seed,
                            sample="laplace", certify=True, sigma_s=sigma_s, c=c,
                            exclude=exclude, **(cab_options or {})))
    return Prediction(macro, cab, cab_from, wall)


def _stage(folder: Path | None, name: str, say: Callable[[str], None], run):
    """``(result, seconds)`` of one fit: loaded from ``folder/<name>.npz`` if there, else run
    and saved there."""
    path = None if folder is None else folder / f"{name}.npz"
    if path is not None and path.exists():
        result, _, info = load_result(path)
        say(f"{name}: loaded from {path}")
        return result, float(info.get("wall_s", float("nan")))
    say(f"{name}: fitting")
    t0 = time.perf_counter()
    result = run()
    dt = time.perf_counter() - t0
    converged = np.all(result.converged) if isinstance(result, FitResult) else (
        f"{int(np.sum(result.converged))}/{np.size(result.converged)}")
    say(f"{name}: {dt:.0f} s, converged {converged}")
    if path is not None:
        save_result(path, result, info={"stage": name, "wall_s": dt})
    return result, dt
