"""The image-position term (paper §3.2.1): the quasar images must map to one source position.

The fitted image positions ``theta_i`` (the :class:`~jaxcab.light.point_source.PointSources`
positions, free within the astrometric uncertainty ``sigma``, 4 mas in the paper) are ray-shot
through *their own* cutout's lens (lens ``i`` of a
:class:`~jaxcab.likelihood.problem.PerCutout`, image ``i`` belonging to cutout ``i``; the one
lens of a macromodel), ``beta_i = theta_i - alpha_i(theta_i)``, and their scatter around the
mean ``beta_bar = mean_i beta_i`` is penalised as an image-plane displacement:

    chi²_src = sum_i delta_i^T (A_i^T A_i)^(-1) delta_i / sigma²,   delta_i = beta_bar - beta_i,

with ``A_i`` the lensing Jacobian at ``theta_i``: a source-plane offset ``delta`` corresponds to
the image-plane offset ``A^-1 delta``, and the image-plane covariance ``sigma² 1`` maps to
``sigma² A^T A`` in the source plane. This is lenstronomy's ``source_position_likelihood``
(``PositionLikelihood``, ``image2source_covariance``: ``Sigma_beta = A^T Sigma_theta A``,
``logL -= delta^T Sigma_beta^-1 delta / 2``, the mean of the ``beta_i`` as the source), the
same as ``|A_i^-1 delta_i|² / sigma²`` for a symmetric ``A`` (any lens with a potential),
without its optional hard bound. lenstronomy cannot use per-image lens subsets here (the CAB
set-up); this term can.

Optionally, a Gaussian prior of the ``theta_i`` around measured positions ``(x_obs, y_obs)``
with rms ``sigma_obs`` per axis: ``chi²_obs = sum_i |theta_i - theta_obs_i|² / sigma_obs²``.
The log-likelihood contribution is ``-(chi²_src + chi²_obs) / 2``.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxcab._checks import as_float, check_range
from jaxcab.lensing import jacobian, ray_shoot
from jaxcab.light.point_source import PointSources
from jaxcab.likelihood.problem import PerCutout
from jaxcab.mass.base import LensProfile

#: astrometric uncertainty of the quasar images assumed by the paper (arcsec)
DEFAULT_SIGMA_ASTRO = 0.004


def _optional(value):
    return None if value is None else as_float(value)


class ImagePositions(eqx.Module):
    """Settings of the image-position term (see the module docstring).

    ``sigma``: image-plane rms of the source-position term (arcsec, > 0; default 4 mas);
    ``x_obs``, ``y_obs``: measured image positions (arcsec, ``(n,)``), or None for no prior;
    ``sigma_obs``: rms of that prior per axis (arcsec; default ``sigma``).
    """

    sigma: Float[Array, ""] = eqx.field(converter=as_float, default=DEFAULT_SIGMA_ASTRO)
    x_obs: Float[Array, " n"] | None = eqx.field(converter=_optional, default=None)
    y_obs: Float[Array, " n"] | None = eqx.field(converter=_optional, default=None)
    sigma_obs: Float[Array, ""] | None = eqx.field(converter=_optional, default=None)

    def __check_init__(self):
        check_range("sigma", self.sigma, 0.0, lo_open=True, owner="ImagePositions")
        if (self.x_obs is None) != (self.y_obs is None):
            raise ValueError("ImagePositions: give both x_obs and y_obs, or neither")
        if self.x_obs is not None:
            if np.ndim(self.x_obs) != 1 or np.shape(self.x_obs) != np.shape(self.y_obs):
                raise ValueError(
                    "ImagePositions.x_obs, y_obs must be 1-D of one length, got shapes "
                    f"{np.shape(self.x_obs)}, {np.shape(self.y_obs)}"
                )
            check_range("x_obs", self.x_obs, owner="ImagePositions")
            check_range("y_obs", self.y_obs, owner="ImagePositions")
        if self.sigma_obs is not None:
            check_range("sigma_obs", self.sigma_obs, 0.0, lo_open=True, owner="ImagePositions")


def source_positions(
    lens: LensProfile | PerCutout, point_sources: PointSources
) -> tuple[Float[Array, " n"], Float[Array, " n"], Float[Array, "n 2 2"]]:
    """``beta_i`` (x and y) of each image through its own lens, and the Jacobians ``A_i``."""
    x, y = point_sources.x, point_sources.y
    if isinstance(lens, PerCutout):
        if lens.n != point_sources.n_linear:
            raise ValueError(
                f"{point_sources.n_linear} point sources for {lens.n} per-cutout lenses: image "
                "i must belong to cutout i"
            )
        bx, by = jax.vmap(ray_shoot)(lens.lens, x, y)
        jac = jax.vmap(jacobian)(lens.lens, x, y)
    else:
        bx, by = ray_shoot(lens, x, y)
        jac = jacobian(lens, x, y)
    return bx, by, jac


def image_position_residuals(
    lens: LensProfile | PerCutout, point_sources: PointSources, positions: ImagePositions
) -> Float[Array, " m"]:
    """The residual vector ``r`` of the term, ``sum(r²) = chi²_src + chi²_obs``: the
    image-plane offsets ``A_i^-T delta_i / sigma`` (x then y of every image), then, with a
    prior, ``(theta_i - theta_obs_i) / sigma_obs``. Its Jacobian gives the Gauss-Newton
    (Fisher) curvature ``2 J^T J`` of the chi², exact where the residuals vanish."""
    bx, by, jac = source_positions(lens, point_sources)
    dx, dy = jnp.mean(bx) - bx, jnp.mean(by) - by
    a, b, c, d = jac[:, 0, 0], jac[:, 0, 1], jac[:, 1, 0], jac[:, 1, 1]
    det = a * d - b * c
    # A^-T delta = [[d, -c], [-b, a]] delta / det
    ux = (d * dx - c * dy) / det
    uy = (-b * dx + a * dy) / det
    r_src = jnp.concatenate([ux, uy]) / positions.sigma
    if positions.x_obs is None:
        return r_src
    if positions.x_obs.shape != point_sources.x.shape:
        raise ValueError(
            f"{positions.x_obs.shape[0]} measured positions for {point_sources.n_linear} "
            "point sources"
        )
    s_obs = positions.sigma if positions.sigma_obs is None else positions.sigma_obs
    r_obs = jnp.concatenate([point_sources.x - positions.x_obs,
                             point_sources.y - positions.y_obs]) / s_obs
    return jnp.concatenate([r_src, r_obs])


def image_position_chi2(
    lens: LensProfile | PerCutout, point_sources: PointSources, positions: ImagePositions
) -> tuple[Float[Array, ""], Float[Array, ""]]:
    """``(chi²_src, chi²_obs)`` of the module docstring (``chi²_obs = 0`` without a prior)."""
    r = image_position_residuals(lens, point_sources, positions)
    n_src = 2 * point_sources.x.shape[0]
    return jnp.sum(r[:n_src] ** 2), jnp.sum(r[n_src:] ** 2)
