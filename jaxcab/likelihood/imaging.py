"""The cutout imaging log-likelihood with the linear amplitudes solved inside.

:func:`log_likelihood` (the entry point, ``eqx.filter_jit``-compiled once per shape and
model structure):

1. design matrix on the cutout pixels (:func:`~jaxcab.likelihood.design.design_matrix`):
   per-cutout or shared lens, one shared source, the point sources on every cutout;
2. weighted least squares for the amplitudes with weights ``1 / C_D`` (data-based variance,
   :mod:`~jaxcab.likelihood.linear`), like lenstronomy's ``ImageLinearFit``;
3. ``log L = -chi² / 2`` with ``chi² = sum_mask (model - data)² / C_D_model`` and
   ``C_D_model = sigma_bkg² + max(model, 0) / t_exp`` of the solved model, as lenstronomy's
   ``ImageData.log_likelihood``: no ``log det C`` term (it would depend on the model through
   ``C_D_model``; lenstronomy leaves it out and so does this, so values agree);
4. ``marginalize=True``: the amplitudes integrated out with a flat prior,
   ``log L_marg = log L(a_hat) - 1/2 log det(A W A^T)`` with the data-based ``W = C_D^-1``:
   lenstronomy's ``source_marg=True`` (``de_lens.marginalization_new(M_inv, d_prior=None)``
   = ``1/2 log det M^-1``), without its ``linear_prior`` option and without the constant
   ``n_lin/2 log 2 pi`` (neither depends on the parameters);
5. a :class:`~jaxcab.imaging.pixel_psf.PixelPSF` with a ``variance_map`` adds, as
   lenstronomy 1.14.2's ``ImageModel._error_map_psf`` (``fix_psf_variance_map=False``), the
   PSF-model variance ``E = sum_k A_k² V(x - x_k)`` around every point source ``k`` to both
   variances (solve weights ``1 / (C_D + E)``, likelihood ``C_D_model + E``): see
   :func:`psf_variance`. lenstronomy does not take ``A_k`` from the linear solve (and does
   not iterate): it estimates it from the *data*, ``max(sum of the 5 x 5 data pixels at
   (round(col - 0.49999), round(row - 0.49999)), 0) / (sum of the kernel's central 5 x 5)``,
   0 within 3 pixels of the frame edge; so does jaxcab (on the cutout pixels of that box,
   which :class:`~jaxcab.observation.Observation` checks hold the whole box). ``A_k`` is
   piecewise constant in the positions: no gradient flows through it. A problem made from
   an observation (:func:`~jaxcab.likelihood.problem.problem_for`) fixes the boxes at the
   observed image positions, so the likelihood has no steps where a model position crosses
   a pixel edge (lenstronomy's differs from it only there);
6. optionally the image-position term (:mod:`~jaxcab.likelihood.positions`):
   ``log L += -(chi²_src + chi²_obs) / 2``.

Batches: ``data`` with a leading realisation axis gives results with that axis; the design
matrix is computed once and only the solve is vmapped. Any argument may also be vmapped by
the caller (parameter batches, realisations with their own parameters).
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxcab.imaging.noise import variance
from jaxcab.imaging.pixel_psf import amplitude_box, has_psf_variance_map, variance_map_basis_xy
from jaxcab.light.base import LightProfile
from jaxcab.light.point_source import PointSources
from jaxcab.likelihood.design import Lens, design_matrix
from jaxcab.likelihood.lens_light import SourceAndLensLight
from jaxcab.likelihood.linear import DEFAULT_DEGENERATE_TOL, DEFAULT_RIDGE, solve_weighted
from jaxcab.likelihood.positions import ImagePositions, image_position_chi2
from jaxcab.likelihood.problem import CutoutData, CutoutProblem

#: condition number of the Jacobi-scaled normal matrix above which a solve is flagged
DEFAULT_COND_MAX = 1e10


class LikelihoodResult(eqx.Module):
    """Result of :func:`log_likelihood`; data-dependent fields get a leading realisation axis
    for batched data.

    - ``log_likelihood``: the total (imaging, marginalisation term if asked, positions);
    - ``log_likelihood_imaging``: ``-chi²/2`` (minus ``1/2 log det M`` if marginalised);
    - ``chi2``: imaging chi² over the ``n_pixels`` cutout pixels;
    - ``chi2_positions``, ``chi2_prior``: the image-position terms (0 when not used);
    - ``amplitudes``: solved linear amplitudes ``(n_lin,)`` (source basis, then point sources;
      put them back with :func:`~jaxcab.likelihood.design.with_amplitudes`);
    - ``model``: the model cutouts ``(n_cut, H, W)`` (0 on padded pixels);
    - ``log_det_M``: ``log det(A W A^T)``; ``condition_number``: of the Jacobi-scaled normal
      matrix (see :mod:`~jaxcab.likelihood.linear`);
    - ``degenerate``: ``(n_lin,)`` columns dropped from the solve (amplitude 0);
    - ``ill_conditioned``: ``condition_number > cond_max`` or any degenerate column;
    - ``n_pixels``: number of likelihood pixels (an integer array: the problem's mask sum);
    - ``residuals``: ``(model - data) / sqrt(var)`` on the likelihood pixels, 0 elsewhere
      ``(n_cut, H, W)``: ``chi2 = sum(residuals²)`` (the least-squares solvers' vector).
    """

    log_likelihood: Float[Array, "*n"]
    log_likelihood_imaging: Float[Array, "*n"]
    chi2: Float[Array, "*n"]
    chi2_positions: Float[Array, ""]
    chi2_prior: Float[Array, ""]
    amplitudes: Float[Array, "*n n_lin"]
    model: Float[Array, "*n n_cut H W"]
    log_det_M: Float[Array, "*n"]
    condition_number: Float[Array, "*n"]
    degenerate: Bool[Array, "*n n_lin"]
    ill_conditioned: Bool[Array, "*n"]
    n_pixels: Int[Array, ""]
    residuals: Float[Array, "*n n_cut H W"]


#: half-width (pixels) of lenstronomy's amplitude box (``kernel_util.estimate_amp``: 5 x 5)
_AMP_BOX = 2


def psf_variance_amplitudes(
    problem: CutoutProblem, data: Float[Array, "n_cut H W"], point_sources: PointSources
) -> Float[Array, " n_ps"]:
    """The point-source amplitudes of the PSF variance term, from the data as lenstronomy
    1.14.2's ``kernel_util.estimate_amp`` (see the module docstring), ``(n_ps,)``; no
    gradient. Counts the cutout pixels of each 5 x 5 box, centred at the point sources, or at
    ``problem.amp_boxes`` where the problem fixes them."""
    if problem.amp_boxes is None:
        xi, yi = amplitude_box(problem.frame, jax.lax.stop_gradient(point_sources.x),
                               jax.lax.stop_gradient(point_sources.y))
    else:
        if problem.amp_boxes.shape[0] != jnp.size(point_sources.x):
            raise ValueError(f"the problem fixes {problem.amp_boxes.shape[0]} PSF-variance "
                             f"amplitude boxes, the model has {jnp.size(point_sources.x)} "
                             "point sources")
        xi, yi = problem.amp_boxes[:, 0], problem.amp_boxes[:, 1]
    n0, n1 = problem.frame.shape  # lenstronomy: num_pix_x, num_pix_y = np.shape(data)
    inside = (xi > 2) & (xi < n0 - 2) & (yi > 2) & (yi < n1 - 2)
    _, h, w = problem.shape
    rows = problem.windows[:, 0, None] + jnp.arange(h)  # (n_cut, H) frame rows
    cols = problem.windows[:, 1, None] + jnp.arange(w)
    in_r = jnp.abs(rows[None] - yi[:, None, None]) <= _AMP_BOX  # (n_ps, n_cut, H)
    in_c = jnp.abs(cols[None] - xi[:, None, None]) <= _AMP_BOX
    box = in_r[..., :, None] & in_c[..., None, :] & problem.mask[None]
    total = jnp.sum(jnp.where(box, data[None], 0.0), axis=(1, 2, 3))
    k = problem.psf.pixel_kernel
    cy, cx = (k.shape[0] - 1) // 2, (k.shape[1] - 1) // 2
    b = _AMP_BOX
    k_sum = jnp.sum(k[max(cy - b, 0):cy + b + 1, max(cx - b, 0):cx + b + 1])
    return jax.lax.stop_gradient(jnp.where(inside, jnp.maximum(total, 0.0) / k_sum, 0.0))


def psf_variance(
    problem: CutoutProblem, data: Float[Array, "n_cut H W"], point_sources: PointSources
) -> Float[Array, "n_cut H W"]:
    """The PSF-model variance ``E`` (counts/s)² on the cutouts (module docstring, item 5):
    ``psf.variance_map`` times the amplitude² of :func:`psf_variance_amplitudes`, centred on
    each point source; 0 on padded pixels. Needs a PixelPSF with a variance map."""
    psf = problem.psf
    if not has_psf_variance_map(psf):
        raise ValueError("psf_variance needs a PixelPSF with a variance_map")
    amp2 = psf_variance_amplitudes(problem, data, point_sources) ** 2
    u, v = problem.frame.to_aligned(point_sources.x, point_sources.y)

    def one(xc, yc):
        return variance_map_basis_xy(psf, xc, yc, problem.pixel_scale, u, v)

    maps = jax.vmap(one)(problem.x_pix, problem.y_pix)  # (n_cut, n_ps, H, W)
    return jnp.where(problem.mask, jnp.einsum("p,cphw->chw", amp2, maps), 0.0)


def likelihood_variance(problem: CutoutProblem, data: CutoutData,
                        model: Float[Array, "n_cut H W"],
                        point_sources: PointSources | None) -> Float[Array, "n_cut H W"]:
    """The variance of the likelihood for one data set (not a batch) and its solved
    ``model``: ``C_D_model`` (or the fixed noise map's), plus the PSF-model variance where
    the PSF has a variance map (module docstring, items 3 and 5)."""
    var = variance(model, data.noise) if data.fixed_variance is None else data.fixed_variance
    if has_psf_variance_map(problem.psf) and point_sources is not None:
        var = var + psf_variance(problem, data.data, point_sources)
    return var


def _solve_one(columns, mask, noise, shape, d, var_solve, var_fixed, opts, marginalize,
               extra=None):
    if extra is not None:
        var_solve = var_solve + extra
    w = jnp.where(mask, 1.0 / var_solve.ravel(), 0.0)
    sol = solve_weighted(columns, d.ravel(), w, **opts)
    model = (sol.amplitudes @ columns).reshape(shape)
    var = variance(model, noise) if var_fixed is None else var_fixed
    if extra is not None:
        var = var + extra
    chi2 = jnp.sum(jnp.where(mask.reshape(shape), (model - d) ** 2 / var, 0.0))
    resid = jnp.where(mask.reshape(shape), (model - d) / jnp.sqrt(var), 0.0)
    logl = -0.5 * chi2
    if marginalize:
        logl = logl - 0.5 * sol.log_det_M
    return logl, chi2, sol, model, resid


@eqx.filter_jit
def log_likelihood(
    problem: CutoutProblem,
    data: CutoutData,
    lens: Lens,
    source_light: LightProfile | SourceAndLensLight | None,
    point_sources: PointSources | None,
    *,
    positions: ImagePositions | None = None,
    marginalize: bool = False,
    ridge: float = DEFAULT_RIDGE,
    degenerate_tol: float = DEFAULT_DEGENERATE_TOL,
    cond_max: float = DEFAULT_COND_MAX,
) -> LikelihoodResult:
    """Cutout imaging log-likelihood with solved linear amplitudes (see the module docstring).

    ``problem``: the geometry (:func:`~jaxcab.likelihood.problem.make_problem`); ``data``:
    the cutout data (:func:`~jaxcab.likelihood.problem.make_data`), one stack or a batch of
    realisations; ``lens``: a lens shared by all cutouts or a
    :class:`~jaxcab.likelihood.problem.PerCutout` (one lens per cutout); ``source_light``:
    the shared source (its amplitudes are ignored: solved), or a
    :class:`~jaxcab.likelihood.lens_light.SourceAndLensLight` adding the unlensed lens light
    (its amplitudes solved with the others); ``point_sources``: the quasar
    images (positions used, fluxes solved). ``positions``: the image-position term, or None.
    ``ridge``, ``degenerate_tol``: see :mod:`~jaxcab.likelihood.linear`; ``cond_max``: the
    threshold of ``ill_conditioned``. Differentiable in every array field of the models.
    """
    if data.data.shape[-3:] != problem.shape:
        raise ValueError(
            f"data of shape {data.data.shape} does not match the cutouts {problem.shape}"
        )
    columns = design_matrix(problem, lens, source_light, point_sources)
    n_lin = columns.shape[0]
    columns = columns.reshape(n_lin, -1)
    mask = problem.mask.ravel()
    opts = dict(ridge=ridge, degenerate_tol=degenerate_tol)

    use_e = has_psf_variance_map(problem.psf) and point_sources is not None

    def one(d, var_solve, var_fixed):
        extra = psf_variance(problem, d, point_sources) if use_e else None
        return _solve_one(columns, mask, data.noise, problem.shape, d, var_solve, var_fixed,
                          opts, marginalize, extra)

    if data.batched:
        logl, chi2, sol, model, resid = jax.vmap(one)(data.data, data.solve_variance,
                                                      data.fixed_variance)
    else:
        logl, chi2, sol, model, resid = one(data.data, data.solve_variance, data.fixed_variance)

    if positions is not None:
        if point_sources is None:
            raise ValueError("the image-position term needs point sources")
        chi2_pos, chi2_prior = image_position_chi2(lens, point_sources, positions)
    else:
        chi2_pos = chi2_prior = jnp.zeros(())
    total = logl - 0.5 * (chi2_pos + chi2_prior)
    ill = (sol.condition_number > cond_max) | jnp.any(sol.degenerate, axis=-1)
    return LikelihoodResult(
        total,
        logl,
        chi2,
        chi2_pos,
        chi2_prior,
        sol.amplitudes,
        model,
        sol.log_det_M,
        sol.condition_number,
        sol.degenerate,
        ill,
        jnp.sum(problem.mask),
        resid,
    )
