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
5. optionally the image-position term (:mod:`~jaxcab.likelihood.positions`):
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
    - ``n_pixels``: number of likelihood pixels (an integer array: the problem's mask sum).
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


def _solve_one(columns, mask, noise, shape, d, var_solve, var_fixed, opts, marginalize):
    w = jnp.where(mask, 1.0 / var_solve.ravel(), 0.0)
    sol = solve_weighted(columns, d.ravel(), w, **opts)
    model = (sol.amplitudes @ columns).reshape(shape)
    var = variance(model, noise) if var_fixed is None else var_fixed
    chi2 = jnp.sum(jnp.where(mask.reshape(shape), (model - d) ** 2 / var, 0.0))
    logl = -0.5 * chi2
    if marginalize:
        logl = logl - 0.5 * sol.log_det_M
    return logl, chi2, sol, model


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

    def one(d, var_solve, var_fixed):
        return _solve_one(
            columns, mask, data.noise, problem.shape, d, var_solve, var_fixed, opts, marginalize
        )

    if data.batched:
        logl, chi2, sol, model = jax.vmap(one)(data.data, data.solve_variance, data.fixed_variance)
    else:
        logl, chi2, sol, model = one(data.data, data.solve_variance, data.fixed_variance)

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
    )
