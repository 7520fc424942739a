"""Global search for the macromodel: lens candidates from the quasar image positions alone,
ranked by the imaging loss, spread into the starts of the full fit.

The full macromodel loss (imaging + image positions, :mod:`jaxcab.fit.optimise`) is
multimodal: the lens ellipticity/shear orientation, the source position and the source scales
(shapelet ``beta``, Sérsic ``R``) all have distant local optima, and a BFGS started from a
generic guess with the quasar images ~0.1" off in the source plane sees a loss dominated by
the 4 mas image-position term, whose Hessian makes a poor preconditioner. The staged search:

1. :func:`point_source_candidates`: SIE (the EPL at t = 1) + shear from the four measured
   image positions alone, ``n_candidates`` random starts (q, phi, shear, centre, theta_E),
   Levenberg-Marquardt on the image-plane residuals
   ``A_i^-1 (beta_bar - beta_i) / sigma`` (the image-position term of
   :mod:`jaxcab.likelihood.positions`), all starts vmapped in one compiled call. Four images
   give 8 constraints, 6 after the free source position, for 7 lens parameters: the exact
   solutions form a one-dimensional family (the ellipticity-shear degeneracy), and the
   random starts land at different points of it (weak priors keep it bounded), besides the
   distinct discrete optima (e.g. the major axis on either side of the images).
2. :func:`select_candidates`: the candidates whose position chi² is within ``chi2_max`` of the
   best, ranked by the full loss (their lens, a generic source at the mean ray-shot image
   position), thinned to distinct lenses.
3. :func:`spread_starts`: the starts of the full fit, candidate ``k mod n`` with the source
   scales spread on a log grid (see :func:`jaxcab.fit.optimise.make_starts`).

:func:`search_starts` runs the three; :func:`jaxcab.fit.fit_macromodel` then runs the full
BFGS from those starts (the preconditioner from the Hessian at the best candidate, whose
images already map to one source position) and a polish from the best start (the
preconditioner recomputed there). Why not a swarm: the loss has ~25 parameters, 4 of them
image positions fixed to ~mas; the point-source stage solves the part of the problem that
has the distant optima (the lens orientation) for the cost of a few hundred ray shootings,
and gradients do the rest (``benchmarks/bench_macro_global.py`` compares with lenstronomy's
PSO).
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float

from jaxcab.fit.optimise import DEFAULT_PRIOR_WIDTH, BFGSOptions, Objective, evaluate
from jaxcab.fit.setups import MacroModel, macro_params, source_params
from jaxcab.fit.transforms import Ellipticity, amplitude_angle, q_phi_from_ellipticity
from jaxcab.lensing import ray_shoot
from jaxcab.mass.shear import Shear
from jaxcab.mass.sie import SIE, sie_inv_r, sie_values
from jaxcab.mocks.lens_sampling import EPLShearParams, MockLensParams

#: prior widths of the point-source stage on the unconstrained ellipticity and the shear
#: components: they keep the one flat direction bounded (the 4 mas position term is ~1e4
#: times stiffer across it)
PS_PRIOR_E, PS_PRIOR_GAMMA = 1.0, 0.3
#: candidates with q < Q_MIN (outside the EPL series' converged range) or a shear above
#: GAMMA_MAX are dropped
Q_MIN, GAMMA_MAX = 0.2, 0.4


def check_image_positions(x, y) -> tuple[np.ndarray, np.ndarray]:
    """The measured image positions as float arrays; ``ValueError`` unless there are exactly
    four finite ones (a quad) of one shape."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.ndim != 1 or x.shape != y.shape:
        raise ValueError(f"image positions must be two 1-D arrays of one length, got shapes "
                         f"{x.shape}, {y.shape}")
    if x.size != 4:
        raise ValueError(f"the macromodel fit needs the 4 image positions of a quad, got "
                         f"{x.size}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError(f"image positions must be finite, got x={x}, y={y}")
    if np.min(np.hypot(x[:, None] - x[None], y[:, None] - y[None])[np.triu_indices(4, 1)]) \
            < 1e-6:
        raise ValueError(f"two image positions coincide: x={x}, y={y}")
    return x, y


def _lens_from_v(v):
    """SIE (the EPL at t = 1, analytic: cheaper to compile) + shear of the stage-1 vector
    ``v = [log theta_E, u_e (2), cx, cy, g1, g2]``."""
    e = Ellipticity().forward(v[1:3])
    q, phi = q_phi_from_ellipticity(e)
    gamma, phi_ext = amplitude_angle(v[5:7], 2)
    return SIE(jnp.exp(v[0]), q, phi, v[3], v[4]) + Shear(gamma, phi_ext)


def _lens_hessian(lens, x: Float[Array, " 4"], y: Float[Array, " 4"]):
    """``(f_xx, f_xy, f_yy)`` (each ``(4,)``) of the stage-1 SIE + shear at ``(x, y)``, closed
    form: in the SIE's frame ``d alpha_i / d x_j = b (r² delta_ij - x_i x_j)~ / (psi r²)`` (the
    rule of :mod:`jaxcab.mass.sie`'s JVP, 0 at the centre), plus the shear's constants. Equal
    to :func:`jaxcab.lensing.hessian` to rounding."""
    sie, shear = lens.components
    c, s = jnp.cos(sie.phi), jnp.sin(sie.phi)
    dx, dy = x - sie.center_x, y - sie.center_y
    x1, x2 = c * dx + s * dy, -s * dx + c * dy
    psi, ok = sie_values(x1, x2, sie.q**2)[2:4]
    inv = sie.theta_E * jnp.sqrt(sie.q) * sie_inv_r(x1, x2, psi, ok)
    a11, a12, a22 = x2**2 * inv, -x1 * x2 * inv, x1**2 * inv
    f_xx = c * c * a11 - 2 * c * s * a12 + s * s * a22 + shear.gamma1
    f_yy = s * s * a11 + 2 * c * s * a12 + c * c * a22 - shear.gamma1
    f_xy = c * s * (a11 - a22) + (c * c - s * s) * a12 + shear.gamma2
    return f_xx, f_xy, f_yy


def _residuals(v: Float[Array, " 7"], args) -> Float[Array, " 12"]:
    """The 8 image-plane position residuals ``A_i^-1 (beta_bar - beta_i) / sigma`` (x then
    y) and the 4 prior terms of the stage-1 vector ``v``; ``args = (x, y, sigma)``."""
    x, y, sigma = args
    lens = _lens_from_v(v)
    bx, by = ray_shoot(lens, x, y)
    # the closed-form Hessian, not jaxcab.lensing.jacobian's autodiff one: the LM's Jacobian
    # of these residuals would otherwise differentiate the SIE's custom JVP rule (~2x the
    # compile time)
    f_xx, f_xy, f_yy = _lens_hessian(lens, x, y)
    a, b, d = 1.0 - f_xx, -f_xy, 1.0 - f_yy
    dx, dy = jnp.mean(bx) - bx, jnp.mean(by) - by
    det = a * d - b * b
    ux = (d * dx - b * dy) / det / sigma
    uy = (-b * dx + a * dy) / det / sigma
    prior = jnp.concatenate([v[1:3] / PS_PRIOR_E, v[5:7] / PS_PRIOR_GAMMA])
    return jnp.concatenate([ux, uy, prior])


@eqx.filter_jit
def _ps_fit_batch(e0: Float[Array, "n 2"], w0: Float[Array, "n 5"], x: Float[Array, " 4"],
                  y: Float[Array, " 4"], sigma: Float[Array, ""], max_steps: int):
    """Levenberg-Marquardt from each start (ellipticity ``e0``, the other entries ``w0`` =
    [log theta_E, cx, cy, g1, g2] of the stage-1 vector) and what the candidates are made
    of, in one compiled call (the conversions outside it would each compile on their own):
    ``(v, chi2, q, phi, gamma_ext, phi_ext, beta_x, beta_y)`` with ``chi2`` (n,) the
    position chi² (inf where not finite), the fitted lens's axis ratio, angle and shear, and
    ``beta`` the mean source position of the images (of the start where the fit is not
    finite)."""
    solver = optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10)
    v0 = jnp.concatenate([w0[:, :1], jax.vmap(Ellipticity().inverse)(e0), w0[:, 1:]], axis=1)

    def one(v):
        # jac="bwd" materialises the 12 x 7 Jacobian (jax.jacrev). The default "fwd" keeps
        # jax.linearize's ~340 intermediates of the residuals as the Jacobian operator, which
        # the vmapped while loop carries (twice) and selects on at every step: ~4x the
        # compile time, ~10x the run time (benchmarks/bench_ps_fit.py). jacrev, not jacfwd:
        # it runs ~5x faster here.
        sol = optx.least_squares(_residuals, solver, v, (x, y, sigma), max_steps=max_steps,
                                 options=dict(jac="bwd"), throw=False)
        r = _residuals(sol.value, (x, y, sigma))
        chi2 = jnp.sum(r[:8] ** 2)
        return sol.value, jnp.where(jnp.isfinite(chi2), chi2, jnp.inf)

    v, chi2 = jax.vmap(one)(v0)
    v_ok = jnp.where(jnp.isfinite(chi2)[:, None], v, v0)
    bx, by = jax.vmap(lambda vi: ray_shoot(_lens_from_v(vi), x, y))(v_ok)
    q, phi = q_phi_from_ellipticity(jax.vmap(Ellipticity().forward)(v[:, 1:3]))
    return (v, chi2, q, phi, *amplitude_angle(v[:, 5:7], 2), jnp.mean(bx, axis=1),
            jnp.mean(by, axis=1))


@dataclasses.dataclass(frozen=True)
class PointSourceCandidates:
    """Stage-1 lenses: ``theta_E``, ``t``, ``q``, ``phi``, ``gamma_ext``, ``phi_ext``,
    ``center_x``, ``center_y`` (each ``(n,)``, physical units: arcsec, rad), ``chi2`` (n,)
    image-position chi² (image plane, ``sigma``), ``beta_x``, ``beta_y`` (n,) the mean
    source position of the images."""

    theta_E: np.ndarray
    t: np.ndarray
    q: np.ndarray
    phi: np.ndarray
    gamma_ext: np.ndarray
    phi_ext: np.ndarray
    center_x: np.ndarray
    center_y: np.ndarray
    chi2: np.ndarray
    beta_x: np.ndarray
    beta_y: np.ndarray

    @property
    def n(self) -> int:
        return self.chi2.size

    def features(self) -> np.ndarray:
        """``(n, 7)`` comparable coordinates (e1, e2, g1, g2 and centre, theta_E / theta_E
        median) used to tell candidates apart."""
        r = (1 - self.q) / (1 + self.q)
        th = np.median(self.theta_E)
        return np.stack([r * np.cos(2 * self.phi), r * np.sin(2 * self.phi),
                         self.gamma_ext * np.cos(2 * self.phi_ext),
                         self.gamma_ext * np.sin(2 * self.phi_ext),
                         self.center_x / th, self.center_y / th, self.theta_E / th - 1], axis=1)


def point_source_candidates(x_images, y_images, *, n_candidates: int = 64,
                            sigma: float = 0.004, seed: int = 0,
                            max_steps: int = 200) -> PointSourceCandidates:
    """Stage 1 (module docstring): SIE (EPL with t = 1) + shear lenses fitted to the image positions
    (arcsec, ``(4,)``; image-plane rms ``sigma``, arcsec) from ``n_candidates`` random starts:
    theta_E = the mean image distance from their centroid x U(0.8, 1.2), q ~ U(0.4, 1),
    phi ~ U(0, pi), shear ~ U(0, 0.15) at a random angle, centre = centroid + N(0, 0.1
    theta_E) per axis. One compiled, vmapped Levenberg-Marquardt call."""
    x, y = check_image_positions(x_images, y_images)
    if n_candidates < 1:
        raise ValueError(f"n_candidates must be >= 1, got {n_candidates}")
    rng = np.random.default_rng(seed)
    cx, cy = np.mean(x), np.mean(y)
    th = np.mean(np.hypot(x - cx, y - cy))
    n = n_candidates
    q = rng.uniform(0.4, 1.0, n)
    phi = rng.uniform(0, np.pi, n)
    r = (1 - q) / (1 + q)
    e = np.stack([r * np.cos(2 * phi), r * np.sin(2 * phi)], axis=1)
    g, pg = rng.uniform(0, 0.15, n), rng.uniform(0, np.pi, n)
    w0 = np.column_stack([np.log(th * rng.uniform(0.8, 1.2, n)),
                          cx + 0.1 * th * rng.normal(size=n), cy + 0.1 * th * rng.normal(size=n),
                          g * np.cos(2 * pg), g * np.sin(2 * pg)])
    v, chi2, q, phi, gamma, phi_ext, bx, by = (np.asarray(a) for a in _ps_fit_batch(
        jnp.asarray(e), jnp.asarray(w0), jnp.asarray(x), jnp.asarray(y),
        jnp.asarray(sigma, jnp.float64), max_steps))
    # outside the EPL series' converged range or an implausible shear: not a candidate
    chi2 = np.where((q >= Q_MIN) & (gamma <= GAMMA_MAX), chi2, np.inf)
    arrs = dict(theta_E=np.exp(v[:, 0]), q=q, phi=phi, gamma_ext=gamma, phi_ext=phi_ext,
                center_x=v[:, 3], center_y=v[:, 4], beta_x=bx, beta_y=by)
    return PointSourceCandidates(t=np.ones(n), chi2=chi2, **arrs)


def select_candidates(cands: PointSourceCandidates, scores: Float[Array, " n"], n_select: int,
                      *, chi2_max: float = 25.0, min_distance: float = 0.02) -> np.ndarray:
    """Indices of up to ``n_select`` candidates: those with a finite ``score`` (the full
    loss) and a position chi² within ``chi2_max`` of the best, best score first, skipping any
    within ``min_distance`` (in :meth:`PointSourceCandidates.features`) of one already taken;
    if too few are distinct, the best remaining are added. At least one index."""
    scores = np.asarray(scores, dtype=float)
    ok = np.isfinite(scores) & np.isfinite(cands.chi2)
    if not np.any(ok):
        raise ValueError("no point-source lens candidate has a finite loss: check the image "
                         "positions and the data")
    ok &= cands.chi2 <= np.min(cands.chi2[ok]) + chi2_max
    order = [int(i) for i in np.argsort(np.where(ok, scores, np.inf)) if ok[i]]
    feats = cands.features()
    taken: list[int] = []
    for i in order:
        if len(taken) == n_select:
            break
        if all(np.linalg.norm(feats[i] - feats[j]) > min_distance for j in taken):
            taken.append(i)
    for i in order:
        if len(taken) == n_select:
            break
        if i not in taken:
            taken.append(i)
    return np.asarray(taken)


def candidate_params(setup: MacroModel, cands: PointSourceCandidates, i: int, x_images,
                     y_images, *, R_sersic: float, n_sersic: float = 1.0,
                     beta_frac: float = 0.5) -> dict:
    """The full parameter dict of candidate ``i``: its lens (multipoles at 1e-3, see
    :func:`~jaxcab.fit.setups.macro_params`), a round-ish Sérsic (``R_sersic``, ``n_sersic``,
    q = 0.9) + shapelets (``beta = beta_frac R``) at its mean source position, the measured
    image positions."""
    lp = MockLensParams(EPLShearParams(
        float(cands.theta_E[i]), float(cands.t[i]), float(cands.q[i]), float(cands.phi[i]),
        float(cands.gamma_ext[i]), float(cands.phi_ext[i]), float(cands.center_x[i]),
        float(cands.center_y[i])))
    src = source_params(R_sersic, n_sersic, 0.9, 0.0, float(cands.beta_x[i]),
                        float(cands.beta_y[i]), beta_frac * R_sersic)
    return macro_params(lp, src, x_images, y_images, multipoles=setup.multipoles)


def spread_starts(space, u_candidates: np.ndarray, n_starts: int, *,
                  scale_range: tuple[float, float] = (1 / 3, 3.0),
                  scales=("beta_shapelets", "R_sersic"), seed: int = 0) -> np.ndarray:
    """``(n_starts, n)`` starts: start ``k`` is candidate ``k mod n_cand`` (unconstrained,
    ``(n_cand, n)``); starts ``>= 1`` multiply the source ``scales`` by factors on a log grid
    over ``scale_range`` (one random permutation per scale). Start 0 is candidate 0 as is."""
    u_candidates = np.atleast_2d(np.asarray(u_candidates, dtype=float))
    if n_starts < 1:
        raise ValueError(f"n_starts must be >= 1, got {n_starts}")
    idx = np.arange(n_starts) % u_candidates.shape[0]
    starts = u_candidates[idx].copy()
    if n_starts == 1:
        return starts
    rng = np.random.default_rng(seed)
    sl = space.slices()
    logs = np.linspace(np.log(scale_range[0]), np.log(scale_range[1]), n_starts - 1)
    for name in scales:
        if name in sl:
            starts[1:, sl[name]] += rng.permutation(logs)[:, None]
    return starts


@dataclasses.dataclass(frozen=True)
class SearchInfo:
    """What the staged search did: ``candidates`` (stage 1, all of them), ``unique`` (indices
    of the distinct finite ones, by position chi²), ``scores`` (their full loss at the
    generic source), ``selected`` (indices into ``candidates`` of the lenses the starts use,
    best score first)."""

    candidates: PointSourceCandidates
    unique: np.ndarray
    scores: np.ndarray
    selected: np.ndarray


def _unique(cands: PointSourceCandidates, min_distance: float, n_max: int) -> np.ndarray:
    feats = cands.features()
    taken: list[int] = []
    for i in np.argsort(cands.chi2):
        if not np.isfinite(cands.chi2[i]) or len(taken) == n_max:
            break
        if all(np.linalg.norm(feats[i] - feats[j]) > min_distance for j in taken):
            taken.append(int(i))
    return np.asarray(taken, dtype=int)


def search_starts(setup: MacroModel, problem, data, positions, x_images, y_images, *,
                  n_starts: int, n_candidates: int = 64, n_scored: int = 16, seed: int = 0,
                  prior_width: float = DEFAULT_PRIOR_WIDTH, min_distance: float = 0.02,
                  scale_range: tuple[float, float] = (1 / 3, 3.0), extra=None,
                  solver: BFGSOptions | None = None):
    """Stages 1-3 of the module docstring: ``(params0, u_starts, info)`` with ``params0``
    the best-scored candidate (constrained; the preconditioner's centre), ``u_starts``
    ``(n_starts, n)`` and a :class:`SearchInfo`. Up to ``n_scored`` distinct candidates are
    scored with the full loss on the first data set (``data``: a
    :class:`~jaxcab.likelihood.problem.CutoutData`). The generic source: R_sersic = 0.13
    theta_E (0.2" at theta_E = 1.5"), n = 1, q = 0.9, beta = R / 2. ``extra``: entries
    added to every candidate (the lens-light guess of a set-up with lens light). ``solver``:
    the one of the fit that follows (its compiled program scores the candidates:
    :func:`~jaxcab.fit.optimise.evaluate`)."""
    x, y = check_image_positions(x_images, y_images)
    cands = point_source_candidates(x, y, n_candidates=n_candidates, seed=seed,
                                    sigma=float(positions.sigma))
    uniq = _unique(cands, min_distance, n_scored)
    if uniq.size == 0:
        raise ValueError("no lens fits the image positions (every point-source candidate "
                         "failed): check that they are the four images of one quad")
    r_s = 0.13 * float(np.median(cands.theta_E[uniq]))
    space = setup.space
    u_all = np.stack([np.asarray(space.to_unconstrained(
        {**candidate_params(setup, cands, int(i), x, y, R_sersic=r_s), **(extra or {})}))
        for i in uniq])
    # the full loss without the weak prior, by the fit's own compiled program
    loss, _ = evaluate(Objective(setup, problem, positions, u_all[0], prior_width), u_all,
                       data, n_starts=n_starts, solver=solver)
    scores = loss - 0.5 * np.sum(((u_all - u_all[0]) / prior_width) ** 2, axis=1)
    sub = dataclasses.replace(cands, **{f.name: getattr(cands, f.name)[uniq]
                                        for f in dataclasses.fields(cands)})
    pick = select_candidates(sub, scores, min(n_starts, uniq.size), chi2_max=np.inf,
                             min_distance=0.0)
    u_sel = u_all[pick]
    starts = spread_starts(space, u_sel, n_starts, scale_range=scale_range, seed=seed)
    params0 = space.to_constrained(jnp.asarray(u_sel[0]))
    return params0, starts, SearchInfo(cands, uniq, scores, uniq[pick])
