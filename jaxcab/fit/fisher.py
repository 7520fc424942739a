"""Fisher forecasts of the log flux ratios of a quad (no fit needed).

At a parameter point ``p`` (the truth, or a fit), for the cutout imaging likelihood with
Gaussian pixel noise of (diagonal) variance ``C``:

    F = J^T C^-1 J,   J = d m / d p,

``m`` the noiseless model pixels of the cutouts (mask pixels only), ``J`` by forward-mode
autodiff (``jax.jacfwd``) of :func:`~jaxcab.likelihood.render_cutouts` with the linear
amplitudes held at their solved values. ``C`` is the model-based variance
``sigma_bkg² + max(m, 0) / t_exp`` of that model (the likelihood's ``C_D_model``; equal to the
expected data variance at the truth), or the square of a given noise map. The dependence of
``C`` on the parameters is left out, as the likelihood leaves out ``log det C``; at a
zero-residual point ``F`` is then exactly the Hessian of ``-log L`` (the Gauss-Newton terms
with ``m - d`` vanish).

Compilation: all autodiff (the amplitude solve, ``J``, ``C``, the image-position term,
``G``) is one ``eqx.filter_jit`` function, :func:`fisher_information` ``(setup, problem,
data, v, positions)``, compiled once per set-up / problem structure and array shapes and
cached across calls: new data values (a brightness scan), noise levels or parameter points
reuse it (:data:`TRACE_COUNT` counts its traces). The static parts of the key are the
set-up's structure (``n_max``, lens light, multipoles) and the problem's frame, padded
cutout shape and supersampling; the CAB signs, ``quasar_source`` and the cutout placement
are traced, so another lens of the same suite reuses the compiled code. The algebra after
it (profiling, gauge, inversion, propagation) is numpy, milliseconds.

The image-position term: the macromodel fits (:func:`~jaxcab.fit_macromodel`) add the
term of :mod:`jaxcab.likelihood.positions` (4 mas), which pins the point-source positions
far more tightly than the pixels do (it halves the macro sigma(F_ij) of the test mock), so
``positions="auto"`` (the default) adds its curvature for the macromodel and nothing for
CAB (``fit_cab`` has no such term), to forecast what the fits measure.

Parameters: the named, *constrained* parameters of :mod:`jaxcab.fit.setups` (the dict a fit
returns, or the truth), flattened in :class:`~jaxcab.fit.transforms.ParameterSpace` order
(sorted names; arrays element by element, named ``"lambda_tan[2]"``). Units are those of the
models, so a Gaussian prior is ``{name: sigma}`` in those units (added as ``1 / sigma²`` on the
diagonal).

Linear amplitudes (Sérsic + shapelet basis, point-source fluxes; ``amp[k]`` in design-matrix
order): ``profile_linear=True`` (the default) replaces the full matrix by the Schur complement

    F_nl - F_nl,lin F_lin,lin^-1 F_lin,nl,

whose inverse is exactly the nonlinear block of the inverse of the full matrix: marginalising
the amplitudes of a Gaussian is the same as profiling them. It is the default because the
likelihood solves the amplitudes (the fit never sees them), the flux ratios do not depend on
them, and the ~26 nearly collinear shapelet columns would otherwise dominate the condition
number of ``F`` and the degeneracy report. ``profile_linear=False`` keeps them as parameters
(named ``amp[k]``) and gives the same nonlinear marginal covariance (tested).

Propagation: ``Cov(F_ij) = G F^-1 G^T`` with ``G = d F_ij / d p`` by autodiff: CAB from
``|lambda_rad lambda_tan|`` of each cutout (paper Eq. mag_CAB), macromodel from ``|mu|`` of the
lens at the point-source positions. Flux-ratio order: :data:`jaxcab.stats.PAIRS`.

The CAB scaling gauge. The CAB set-up (paper Eq. CAB_SIE+MST, with ``alpha0_k = theta_k -
beta_q``) is exactly invariant under a source-plane scaling about ``beta_q``: every stretch
``lambda_rad``, ``lambda_tan`` and its tangential derivatives ``dtan_lambda_tan`` (and
``d2tan_lambda_tan``, ``d3tan_lambda_tan`` with ``"tan3"``) times ``c``, the source's
``R_sersic``, ``beta_shapelets`` and ``source_center - beta_q`` divided by ``c`` (a mass-sheet
transformation of the local model) leave every pixel unchanged, and also every flux ratio
(``G t = 0`` for its tangent ``t``). So the CAB Fisher matrix is exactly singular along ``t``
(measured: smallest/largest eigenvalue 3e-17). ``cab_gauge=True`` (the default) adds
information along that one direction only (unit information in Jacobi-scaled units); since
``G t = 0`` the flux-ratio covariance does not depend on how much (exact for an exact null
direction), and the parameter covariance is that of the gauge where the scale is fixed.
With ``cab_gauge=False`` the singular matrix raises, as below.

Singular or ill-conditioned ``F`` raises ``ValueError`` (never a silent inverse): the
condition number is that of the Jacobi-scaled matrix ``D^-1/2 F D^-1/2`` (``D = diag F``,
so that parameters in different units compare), and the message names the parameters that
do not enter at all (``D = 0``) or the leading entries of the eigenvectors of the smallest
eigenvalues.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import collections
import dataclasses
import numbers
from collections.abc import Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxcab._checks import check_bool
from jaxcab.fit._init import _truth_source, cab_init, lens_light_components
from jaxcab.fit._inputs import fit_inputs
from jaxcab.fit.results import CABResult, FitResult, method_of
from jaxcab.fit.setups import CABModel, MacroModel, macro_params, with_lens_light
from jaxcab.fit.transforms import ParameterSpace
from jaxcab.likelihood.design import design_matrix, render_cutouts, with_amplitudes
from jaxcab.likelihood.imaging import likelihood_variance, log_likelihood
from jaxcab.likelihood.positions import ImagePositions, image_position_residuals
from jaxcab.likelihood.problem import CutoutData, CutoutProblem
from jaxcab.mocks.mock import Mock
from jaxcab.observation import Observation
from jaxcab.stats import PAIR_LABELS
from jaxcab.vocabulary import METHODS, deprecated, method_name

#: condition number of the Jacobi-scaled Fisher matrix above which it is refused
DEFAULT_COND_MAX = 1e12


@dataclasses.dataclass(frozen=True, eq=False)
class Forecast:
    """A Fisher forecast (see the module docstring).

    - ``fisher`` (n, n): the Fisher matrix (priors included; amplitudes profiled out or
      included, ``profile_linear``), in the order of ``parameter_names``;
    - ``covariance`` (n, n): its inverse;
    - ``log_flux_ratios`` (6,): F_ij at the parameter point; ``flux_ratio_jacobian`` (6, n): G;
    - ``log_flux_ratio_covariance`` (6, 6) = G F^-1 G^T; ``sigma`` (6,) its root diagonal;
      ``correlation`` (6, 6);
    - ``condition_number``: of the Jacobi-scaled ``fisher``; ``n_pixels``; ``method``;
    - ``fit_scatter_covariance`` (6, 6): G F^-1 F_pix F^-1 G^T, the predicted covariance of
      best fits over noise realisations (see :attr:`sigma_fit_scatter`);
    - ``unconstrained``: parameters without information that the flux ratios do not depend
      on (e.g. the Sérsic radius of a source whose Sérsic amplitude is 0): exactly
      decoupled, left out of the inversion (their ``covariance`` entries: inf on the
      diagonal, 0 off it); any other parameter without information is an error.
    """

    fisher: np.ndarray
    covariance: np.ndarray
    parameter_names: tuple[str, ...]
    log_flux_ratios: np.ndarray
    flux_ratio_jacobian: np.ndarray
    log_flux_ratio_covariance: np.ndarray
    sigma: np.ndarray
    correlation: np.ndarray
    condition_number: float
    n_pixels: int
    method: str
    profile_linear: bool
    fit_scatter_covariance: np.ndarray | None = None
    unconstrained: tuple[str, ...] = ()

    labels: tuple[str, ...] = PAIR_LABELS

    @property
    def sigma_fit_scatter(self) -> np.ndarray:
        """(6,) predicted std of best fits over noise realisations: the root diagonal of
        ``fit_scatter_covariance`` = G F^-1 F_pix F^-1 G^T (F_pix: the pixels' information
        alone). Below ``sigma`` when the image-position term or priors contribute: they
        constrain without noise of their own (the macromodel's 4 mas term)."""
        return np.sqrt(np.diag(self.fit_scatter_covariance))

    def parameter_sigma(self) -> dict[str, float]:
        """Marginal 1-sigma of every parameter, by name."""
        s = np.sqrt(np.diag(self.covariance))
        return dict(zip(self.parameter_names, (float(v) for v in s), strict=True))


# ------------------------------------------------------------------------ the algebra
def gaussian_fisher(
    jac: Float[np.ndarray, "P n"], var: Float[np.ndarray, " P"]
) -> np.ndarray:
    """``J^T diag(var)^-1 J`` (symmetrised)."""
    jac = np.asarray(jac, dtype=float)
    f = jac.T @ (jac / np.asarray(var, dtype=float)[:, None])
    return 0.5 * (f + f.T)


def _element_names(space: ParameterSpace) -> tuple[str, ...]:
    names = []
    for name, shape in zip(space.names, space.shapes, strict=True):
        if shape == ():
            names.append(name)
        else:
            names.extend(f"{name}[{','.join(map(str, idx))}]" for idx in np.ndindex(*shape))
    return tuple(names)


def _degeneracy_report(eigval, eigvec, names, n_dirs=3, n_top=3) -> str:
    lines = []
    for k in range(min(n_dirs, eigval.size)):
        v = eigvec[:, k]
        top = np.argsort(-np.abs(v))[:n_top]
        terms = " ".join(f"{v[i]:+.2f} {names[i]}" for i in top)
        lines.append(f"  eigenvalue {eigval[k]:.3g}: {terms}")
    return "\n".join(lines)


def invert_fisher(
    fisher: Float[np.ndarray, "n n"],
    names: Sequence[str],
    *,
    cond_max: float = DEFAULT_COND_MAX,
    what: str = "Fisher matrix",
) -> tuple[np.ndarray, float]:
    """``(F^-1, condition number)`` of a symmetric Fisher matrix, via its Jacobi-scaled
    eigen-decomposition. ``ValueError`` if a parameter has no information (``F_ii <= 0``:
    named), or the scaled matrix is not positive definite or has a condition number above
    ``cond_max`` (the most degenerate directions named)."""
    f = np.asarray(fisher, dtype=float)
    names = tuple(names)
    if f.ndim != 2 or f.shape[0] != f.shape[1] or f.shape[0] != len(names):
        raise ValueError(f"{what}: need a square matrix with one name per row, got "
                         f"{f.shape} and {len(names)} names")
    if not np.all(np.isfinite(f)):
        raise ValueError(f"{what} is not finite (a NaN/inf derivative of the model)")
    d = np.diag(f)
    dead = [n for n, v in zip(names, d, strict=True) if not v > 0]
    if dead:
        raise ValueError(f"{what} is singular: no information on {', '.join(dead)} (the "
                         "model does not depend on them); fix them or add a prior")
    s = 1.0 / np.sqrt(d)
    fs = s[:, None] * f * s[None, :]
    w, v = np.linalg.eigh(0.5 * (fs + fs.T))
    cond = float(w[-1] / w[0]) if w[0] > 0 else np.inf
    if not cond <= cond_max:
        raise ValueError(
            f"{what} is singular or ill-conditioned (condition number {cond:.3g} of the "
            f"Jacobi-scaled matrix > {cond_max:.3g}); most degenerate directions (scaled "
            f"units, top parameters):\n{_degeneracy_report(w, v, names)}\n"
            "fix some of these parameters or add priors on them"
        )
    inv = (v / w[None, :]) @ v.T
    cov = s[:, None] * inv * s[None, :]
    return 0.5 * (cov + cov.T), cond


def profile_fisher(
    fisher: Float[np.ndarray, "n n"], n_keep: int, names: Sequence[str], *,
    cond_max: float = DEFAULT_COND_MAX,
) -> np.ndarray:
    """Schur complement ``F_aa - F_ab F_bb^-1 F_ba`` of the last ``n - n_keep`` parameters
    (the ``b`` block, e.g. the linear amplitudes) of a Fisher matrix: the information on the
    first ``n_keep`` with the others marginalised. ``F_bb`` is checked by
    :func:`invert_fisher`."""
    f = np.asarray(fisher, dtype=float)
    b_inv, _ = invert_fisher(f[n_keep:, n_keep:], tuple(names)[n_keep:], cond_max=cond_max,
                             what="Fisher matrix of the linear amplitudes")
    fab = f[:n_keep, n_keep:]
    out = f[:n_keep, :n_keep] - fab @ b_inv @ fab.T
    return 0.5 * (out + out.T)


# ------------------------------------------------------------------- model derivatives
def _flat(space: ParameterSpace, params) -> jnp.ndarray:
    return jnp.concatenate([jnp.ravel(jnp.asarray(params[n], jnp.float64))
                            for n in space.names])


#: how many times :func:`fisher_information` has been traced (= compiled), per set-up
#: class name: a scan at fixed shapes must add at most one (tested)
TRACE_COUNT: collections.Counter = collections.Counter()


class FisherParts(eqx.Module):
    """What :func:`fisher_information` returns (arrays; the algebra after it is numpy).

    ``full`` (n + n_lin, n + n_lin): ``J^T C^-1 J`` of the nonlinear parameters then the
    linear amplitudes (``amp[k]``); ``positions_hessian`` (n, n): the image-position
    term's curvature (zeros without it); ``flux_ratio_jacobian`` (6, n): G;
    ``log_flux_ratios`` (6,);
    ``amplitudes`` (n_lin,): solved against the data at the parameter point; ``model``
    (n_cut, H, W): the model cutouts with those amplitudes.
    """

    full: Float[Array, "m m"]
    positions_hessian: Float[Array, "n n"]
    flux_ratio_jacobian: Float[Array, "6 n"]
    log_flux_ratios: Float[Array, " 6"]
    amplitudes: Float[Array, " n_lin"]
    model: Float[Array, "n_cut H W"]


@eqx.filter_jit
def fisher_information(
    setup: CABModel | MacroModel,
    problem: CutoutProblem,
    data: CutoutData,
    v: Float[Array, " n"],
    positions: ImagePositions | None = None,
) -> FisherParts:
    """The Fisher information of one data set at the flat constrained point ``v`` (n,),
    compiled once per (set-up, problem, data, positions) structure and shapes: the data
    values, the noise levels and ``v`` are traced, so a scan over the arc brightness (new
    data on the same problem) or over parameter points does not recompile.

    The amplitudes are solved against ``data`` (as the likelihood does); ``J`` is taken at
    fixed amplitudes by forward-mode autodiff over all cutout pixels, the padded ones
    weighted 0. ``C``: the model-based variance of the solved model, or the data's fixed
    variance (noise map), plus the PSF-model variance where the PSF has a variance map (as
    the likelihood). ``positions``: the image-position term of the fits, whose
    Gauss-Newton curvature ``J_r^T J_r`` (the Fisher information of ``chi²/2``, ``r`` its
    residuals; its exact Hessian where the images map to one source point, as at the truth)
    is added.
    """
    TRACE_COUNT[type(setup).__name__] += 1
    space = setup.space
    lens, src, ps = setup.build(space.split(v))
    amps = log_likelihood(problem, data, lens, src, ps).amplitudes

    def pixels(vec):
        lens, src, ps = setup.build(space.split(vec))
        src, ps = with_amplitudes(src, ps, amps)
        return jnp.ravel(render_cutouts(problem, lens, src, ps))

    m = pixels(v)
    jac = jax.jacfwd(pixels)(v)
    cols = design_matrix(problem, lens, src, ps).reshape(amps.shape[0], -1).T
    mask = jnp.ravel(problem.mask)
    var = jnp.ravel(likelihood_variance(problem, data, m.reshape(problem.shape), ps))
    w = jnp.where(mask, 1.0 / jnp.where(mask, var, 1.0), 0.0)
    a = jnp.concatenate([jac, cols], axis=1)
    full = a.T @ (a * w[:, None])
    n = space.size
    h_pos = jnp.zeros((n, n))
    if positions is not None:
        def residuals(vec):
            lens, _, ps = setup.build(space.split(vec))
            return image_position_residuals(lens, ps, positions)

        # Gauss-Newton: the Fisher information of the term (its exact Hessian needs fourth
        # derivatives of the potential: minutes to compile with multipoles)
        jr = jax.jacfwd(residuals)(v)
        h_pos = jr.T @ jr
    fr_fn = _log_flux_ratio_fn(setup)
    return FisherParts(0.5 * (full + full.T), 0.5 * (h_pos + h_pos.T), jax.jacfwd(fr_fn)(v),
                       fr_fn(v), amps, m.reshape(problem.shape))


def cab_scaling_direction(setup: CABModel, params) -> np.ndarray:
    """The tangent ``t`` (n,) of the CAB source-plane scaling (module docstring), in flat
    constrained-parameter order: the likelihood and the flux ratios are constant along it."""
    space = setup.space
    sl = space.slices()
    t = np.zeros(space.size)
    for name in ("lambda_rad", "lambda_tan", "dtan_lambda_tan", "d2tan_lambda_tan",
                 "d3tan_lambda_tan"):
        if name in sl:
            t[sl[name]] = np.asarray(params[name])
    for name in ("R_sersic", "beta_shapelets"):
        t[sl[name]] = -np.asarray(params[name])
    t[sl["source_center"]] = -(np.asarray(params["source_center"])
                               - np.asarray(setup.quasar_source))
    return t


def _add_direction(fisher: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``fisher`` plus unit information (Jacobi-scaled units) along direction ``t``."""
    d = np.sqrt(np.maximum(np.diag(fisher), 0.0))
    ts = t * np.where(d > 0, d, 1.0)
    ts = ts / np.linalg.norm(ts)
    u = ts * d
    return fisher + np.outer(u, u)


def _log_flux_ratio_fn(setup):
    space = setup.space
    return lambda v: setup.log_flux_ratios(space.split(v))


# --------------------------------------------------------------------------- inputs
def _problem_and_data(mock_or_data):
    """``(source or None, problem, data)``: the door's inputs of a Mock (its noiseless model
    as the expected data: the forecast does not depend on a draw) or an Observation (its
    data and rms map), or a ``(CutoutProblem, CutoutData)`` pair as given."""
    if isinstance(mock_or_data, Mock | Observation):
        images = mock_or_data.model if isinstance(mock_or_data, Mock) else None
        inp = fit_inputs(mock_or_data, images=images, check_signal=False)
        return inp.source, inp.problem, inp.data
    if (isinstance(mock_or_data, tuple) and len(mock_or_data) == 2
            and isinstance(mock_or_data[0], CutoutProblem)
            and isinstance(mock_or_data[1], CutoutData)):
        problem, data = mock_or_data
        if data.batched:
            raise ValueError("fisher_forecast needs one data set, not a batch of realisations")
        return None, problem, data
    raise TypeError("mock_or_data must be a jaxcab Mock, an Observation or a "
                    "(CutoutProblem, CutoutData) "
                    f"pair, got {type(mock_or_data).__name__}")


def _realization_of(result: CABResult) -> int:
    """The realisation of a CAB fit a forecast takes: the sampled one, else the first
    converged one, else 0."""
    if result.sampled_realization is not None:
        return int(result.sampled_realization)
    ok = np.flatnonzero(result.converged)
    return int(ok[0]) if ok.size else 0


def _unpack(params, model):
    """``(params, model)`` of a ``(model, params)`` pair or a fit result (the CAB's forecast
    realisation); others as given."""
    if isinstance(params, tuple) and len(params) == 2 and isinstance(
            params[0], CABModel | MacroModel):
        model, params = params
    if isinstance(params, FitResult):
        model = params.model if model is None else model
        params = params.params
    if isinstance(params, CABResult):
        k = _realization_of(params)
        model = params.model if model is None else model
        params = {name: v[k] for name, v in params.params.items()}
    if model is not None and not isinstance(model, CABModel | MacroModel):
        raise TypeError(f"model must be a CABModel, a MacroModel or None, got "
                        f"{type(model).__name__}")
    return params, model


def resolve_method(method, params, model=None, *, stacklevel: int = 2) -> str:
    """The method of a forecast of ``params`` (as :func:`fisher_forecast` takes them):
    ``method`` (:data:`METHODS`), or None: that of the set-up ``model`` or of the fit result /
    ``(model, params)`` pair, else ``"cab"``. The old ``"macro"`` (either macromodel) is read
    as the macromodel of the set-up (or of a parameter dict with multipoles), else
    ``"epl_shear"``, with a deprecation warning."""
    if method is not None and not isinstance(method, str):
        raise TypeError(f"method must be one of {METHODS} or None, got "
                        f"{type(method).__name__}")
    params, model = _unpack(params, model)
    if method is None:
        return "cab" if model is None else method_of(model)
    if method == "macro":
        if isinstance(model, MacroModel):
            new = method_of(model)
        elif isinstance(params, Mapping) and "multipole_1" in params:
            new = "epl_shear_multipoles"
        else:
            new = "epl_shear"
        deprecated("macro", new, "method", stacklevel=stacklevel + 1)
        return new
    return method_name(method, METHODS, stacklevel=stacklevel + 1)


def _setup_and_params(mock, params, method, model):
    """``(set-up, params)`` of a forecast by ``method`` (a name of :data:`METHODS`)."""
    params, model = _unpack(params, model)
    multi = method == "epl_shear_multipoles"
    if isinstance(params, str):
        if params != "truth" or mock is None:
            raise ValueError(f"params must be a parameter dict, a (model, dict) pair, a "
                             f"FitResult, or 'truth' with a Mock; got {params!r}")
        t = mock.truth
        if method == "cab":
            cab, params = cab_init(mock, "truth")
            model = cab if model is None else model
        else:
            params = macro_params(t.lens_params, _truth_source(mock), t.x_images, t.y_images,
                                  multipoles=multi)
            comps = lens_light_components(mock)  # a mock made with lens light: model it
            if comps is not None:
                model, params = with_lens_light(
                    model if isinstance(model, MacroModel) else MacroModel(multipoles=multi),
                    params, comps)
    if not isinstance(params, Mapping):
        raise TypeError(f"params must be a parameter dict, got {type(params).__name__}")
    if model is None:
        if method != "cab":
            model = MacroModel(multipoles=multi)
        elif mock is not None:
            # alpha0_k = theta_k - beta_q: beta_q fixed at the mock's true source position
            model = CABModel.from_signs(params["lambda_rad"], params["lambda_tan"],
                                        params["s_tan"], np.asarray(mock.truth.beta))
        else:
            raise ValueError("a CAB forecast on hand-built data needs model=CABModel(...) "
                             "(its quasar_source fixes the shifts alpha0)")
    if method_of(model) != method:
        want = "CABModel" if method == "cab" else f"MacroModel(multipoles={multi})"
        raise ValueError(f"method={method!r} needs a {want}, got {type(model).__name__}"
                         + (f"(multipoles={model.multipoles})"
                            if isinstance(model, MacroModel) else ""))
    params = {k: jnp.asarray(v, jnp.float64) for k, v in params.items()}
    model.space.validate(params)
    return model, params


def _prior_diagonal(priors, space: ParameterSpace) -> np.ndarray:
    out = np.zeros(space.size)
    if not priors:
        return out
    sl = space.slices()
    for name, sigma in priors.items():
        if name not in sl:
            raise ValueError(f"prior on unknown parameter {name!r}; parameters: {space.names}")
        shape = space.shapes[space.names.index(name)]
        s = np.broadcast_to(np.asarray(sigma, dtype=float), shape).ravel()
        if not np.all(np.isfinite(s) & (s > 0)):
            raise ValueError(f"prior sigma of {name!r} must be finite and > 0, got {sigma!r}")
        out[sl[name]] = 1.0 / s**2
    return out


# ------------------------------------------------------------------------ entry point
def _check_options(priors, profile_linear, cab_gauge, cond_max) -> None:
    """``TypeError`` for options of :func:`fisher_forecast` of the wrong type."""
    if priors is not None and not isinstance(priors, Mapping):
        raise TypeError(f"priors must be a dict {{name: sigma}} or None, got "
                        f"{type(priors).__name__}")
    for name, v in (("profile_linear", profile_linear), ("cab_gauge", cab_gauge)):
        check_bool(v, name)
    if isinstance(cond_max, bool) or not isinstance(cond_max, numbers.Real):
        raise TypeError(f"cond_max must be a number, got {type(cond_max).__name__}")


def _positions(positions, setup) -> ImagePositions | None:
    if isinstance(positions, str):
        if positions != "auto":
            raise ValueError(f"positions must be 'auto', None or an ImagePositions, got "
                             f"{positions!r}")
        # as the fits: fit_macromodel has the image-position term (4 mas), fit_cab none
        return ImagePositions() if isinstance(setup, MacroModel) else None
    if positions is not None and not isinstance(positions, ImagePositions):
        raise TypeError(f"positions must be 'auto', None or an ImagePositions, got "
                        f"{type(positions).__name__}")
    return positions


def fisher_forecast(
    mock_or_data,
    params="truth",
    method: str | None = None,
    *,
    model: CABModel | MacroModel | None = None,
    profile_linear: bool = True,
    cab_gauge: bool = True,
    priors: Mapping[str, float | Float[Array, ...]] | None = None,
    positions: ImagePositions | str | None = "auto",
    cond_max: float = DEFAULT_COND_MAX,
) -> Forecast:
    """Fisher forecast of the six log flux ratios (see the module docstring).

    ``mock_or_data``: a :class:`~jaxcab.mocks.Mock` (its noiseless model is the expected
    data) or a ``(CutoutProblem, CutoutData)`` pair (one data set). ``params``: the
    constrained parameter dict of the set-up (names: :mod:`jaxcab.fit.setups`), a
    ``(model, params)`` pair, a :class:`~jaxcab.fit.results.FitResult` (macro), a
    :class:`~jaxcab.fit.results.CABResult` (its sampled realisation, else the first converged
    one), or
    ``"truth"`` (Mock only: the true lens and source, for CAB the CAB quantities of the
    true lens as :func:`~jaxcab.fit.results.cab_init`). ``method``: ``"cab"``,
    ``"epl_shear"`` or ``"epl_shear_multipoles"`` (:mod:`jaxcab.vocabulary`), or None (the
    default): the set-up's of ``model`` or of a fit result / pair, else ``"cab"``; ``model``:
    the set-up (default: the ``MacroModel`` of the method; a ``CABModel`` with the signs of
    the params and ``quasar_source`` the mock's true source position). ``profile_linear``:
    profile the linear amplitudes out (default) or keep them as parameters. ``priors``:
    ``{name: sigma}`` Gaussian priors (constrained units; scalar or the parameter's shape).
    ``cab_gauge``: fix the CAB's exact scaling degeneracy (module docstring; ignored for the
    macromodel). ``positions``: the
    image-position term (:class:`~jaxcab.likelihood.positions.ImagePositions`), None, or
    ``"auto"``: as the fits (the macromodel's 4 mas term of :func:`~jaxcab.fit_macromodel`;
    none for CAB, as :func:`~jaxcab.fit_cab`). ``cond_max``: see :func:`invert_fisher`.
    The amplitudes are solved against the data at ``params``. The derivatives are one
    compiled call, :func:`fisher_information`, reused across calls at the same shapes.
    ``TypeError`` for arguments of the wrong type; the old method ``"macro"`` is read as the
    macromodel of the set-up, with a deprecation warning.
    """
    method = resolve_method(method, params, model, stacklevel=2)
    _check_options(priors, profile_linear, cab_gauge, cond_max)
    mock, problem, data = _problem_and_data(mock_or_data)
    setup, params = _setup_and_params(mock, params, method, model)
    positions = _positions(positions, setup)
    space = setup.space
    names = _element_names(space)
    v = _flat(space, params)
    parts = jax.tree_util.tree_map(np.asarray,
                                   fisher_information(setup, problem, data, v, positions))

    n = space.size
    pixels = np.asarray(parts.full)
    amp_names = tuple(f"amp[{k}]" for k in range(pixels.shape[0] - n))
    full = pixels.copy()
    full[:n, :n] += parts.positions_hessian + np.diag(_prior_diagonal(priors, space))
    if profile_linear:
        fisher = profile_fisher(full, n, names + amp_names, cond_max=cond_max)
        noise_info = profile_fisher(pixels, n, names + amp_names, cond_max=cond_max)
        all_names = names
    else:
        fisher, noise_info, all_names = full, pixels, names + amp_names
    if cab_gauge and isinstance(setup, CABModel):
        t = cab_scaling_direction(setup, params)
        if not profile_linear:
            # the amplitudes' response along t (zero if the basis is scale-free)
            b_inv, _ = invert_fisher(full[n:, n:], amp_names, cond_max=cond_max,
                                     what="Fisher matrix of the linear amplitudes")
            t = np.concatenate([t, -b_inv @ full[n:, :n] @ t])
        fisher = _add_direction(fisher, t)
    g = np.zeros((6, len(all_names)))
    g[:, :n] = parts.flux_ratio_jacobian
    # a parameter with no information and no effect on F_ij is decoupled from everything
    # (zero row and column): dropping it is exact
    free = ~(np.diag(fisher) > 0) & np.all(g == 0, axis=0)
    keep = np.flatnonzero(~free)
    sub = np.ix_(keep, keep)
    cov_k, cond = invert_fisher(fisher[sub], [all_names[i] for i in keep], cond_max=cond_max)
    cov = np.zeros_like(fisher)
    cov[sub] = cov_k
    cov[free, free] = np.inf
    g_k = g[:, keep]
    fr_cov = g_k @ cov_k @ g_k.T
    fr_cov = 0.5 * (fr_cov + fr_cov.T)
    sigma = np.sqrt(np.diag(fr_cov))
    # best fits to noise realisations scatter as F^-1 F_pix F^-1: the position term and
    # the priors add curvature but no noise (sandwich covariance)
    scatter = g_k @ cov_k @ noise_info[sub] @ cov_k @ g_k.T
    return Forecast(
        fisher=fisher, covariance=cov, parameter_names=all_names,
        log_flux_ratios=parts.log_flux_ratios, flux_ratio_jacobian=g,
        log_flux_ratio_covariance=fr_cov, sigma=sigma,
        correlation=fr_cov / np.outer(sigma, sigma), condition_number=cond,
        n_pixels=int(problem.n_pixels), method=method, profile_linear=profile_linear,
        fit_scatter_covariance=0.5 * (scatter + scatter.T),
        unconstrained=tuple(all_names[i] for i in np.flatnonzero(free)),
    )
