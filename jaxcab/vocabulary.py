"""The names of the fit choices, one spelling each, used by the library
(:func:`~jaxcab.fit.fit_macromodel`, :func:`~jaxcab.fit.fisher_forecast`), the command line,
campaign specs, reports and the files they write (``fit_<method>.npz``).

Methods (:data:`METHODS`): ``"epl_shear"`` (EPL + external shear), ``"epl_shear_multipoles"``
(with the m = 1, 3, 4 multipoles), ``"cab"``. Macromodel starts (:data:`MACRO_INITS`):
``"generic"`` (from the data alone) and ``"truth"`` (the mock's true lens).

The spellings of earlier versions are still read, with a :class:`JaxcabDeprecationWarning`
naming the new one: the methods ``"macro"`` and ``"macro_multipoles"``
(:data:`OLD_METHODS`) and the macromodel start None (``"generic"``).
"""

from __future__ import annotations

import warnings

#: the macromodels, in the order the fits and the reports list them
MACRO_METHODS = ("epl_shear", "epl_shear_multipoles")
#: every fit method: the macromodels first (a CAB fit may start from one of them)
METHODS = (*MACRO_METHODS, "cab")
#: how tables and figures name the methods
METHOD_LABELS = {"epl_shear": "EPL + shear", "epl_shear_multipoles": "EPL + shear + multipoles",
                 "cab": "CAB"}
#: the named starts of a macromodel fit
MACRO_INITS = ("generic", "truth")
#: old method spelling -> its name now
OLD_METHODS = {"macro": "epl_shear", "macro_multipoles": "epl_shear_multipoles"}
#: the optimisers of a fit (:mod:`jaxcab.fit.optimise`): BFGS on the loss, then the
#: least-squares solvers on the residual vector
LEAST_SQUARES_SOLVERS = ("levenberg_marquardt", "dogleg", "gauss_newton")
SOLVERS = ("bfgs", *LEAST_SQUARES_SOLVERS)
#: the CAB deflectors (:class:`~jaxcab.fit.setups.CABModel`): SIE + MST, SIS + MST, SIE + MST
#: with free 2nd and 3rd tangential derivatives of lambda_tan (CurvedArcTan3)
CAB_DEFLECTORS = ("sie", "sis", "tan3")
#: what a campaign's CAB fits are made on (:mod:`jaxcab.campaign.worker`): noise realisations
#: of the mock's noiseless model, that model itself (calibrations), or residual resamplings of
#: the CAB's starting macromodel fit on the one observed image (what a user can do)
CAB_IMAGES = ("noisy", "noiseless", "residuals")
#: whose residuals fit_cab resamples on an Observation: the CAB's own fit of the image, or the
#: macromodel it starts from
CAB_RESAMPLE = ("cab", "macro")


class JaxcabDeprecationWarning(DeprecationWarning):
    """An old spelling that still works; the message names the one to use. The command line
    shows these (Python hides a DeprecationWarning raised inside a library by default)."""


def deprecated(old, new, what: str, *, stacklevel: int = 2) -> None:
    """Warn that ``what`` = ``old`` is read as ``new`` (``stacklevel`` as in
    :func:`warnings.warn`, counted from the caller of this function)."""
    warnings.warn(f"{what} {old!r} is deprecated and read as {new!r}: write {new!r}",
                  JaxcabDeprecationWarning, stacklevel=stacklevel + 1)


def method_name(name, allowed: tuple[str, ...] = METHODS, *, what: str = "method",
                stacklevel: int = 2) -> str:
    """``name`` in this vocabulary: an old spelling (:data:`OLD_METHODS`) is mapped with a
    :class:`JaxcabDeprecationWarning`; ``TypeError`` unless a string, ``ValueError`` unless
    (then) one of ``allowed``."""
    if not isinstance(name, str):
        raise TypeError(f"{what} must be a string, one of {allowed}, got "
                        f"{type(name).__name__}")
    if name in OLD_METHODS and OLD_METHODS[name] in allowed:
        deprecated(name, OLD_METHODS[name], what, stacklevel=stacklevel + 1)
        name = OLD_METHODS[name]
    if name not in allowed:
        raise ValueError(f"{what} must be one of {allowed}, got {name!r}")
    return name


def macro_init_name(init, *, what: str = "macro_init", stacklevel: int = 2) -> str:
    """``init`` as one of :data:`MACRO_INITS`: None (the old spelling of ``"generic"``) with a
    :class:`JaxcabDeprecationWarning`; ``TypeError`` unless a string, ``ValueError`` for
    another string."""
    if init is None:
        deprecated(None, "generic", what, stacklevel=stacklevel + 1)
        return "generic"
    if not isinstance(init, str):
        raise TypeError(f"{what} must be one of {MACRO_INITS}, got {type(init).__name__}")
    if init not in MACRO_INITS:
        raise ValueError(f"{what} must be one of {MACRO_INITS}, got {init!r}")
    return init
