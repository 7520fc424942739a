"""Noise: HST-like defaults, the pixel variance, noise realisations, residual resampling.

Units: images are count rates per pixel (e.g. photons/s/pixel, lenstronomy's convention);
``sigma_bkg`` is the background rms in the same units, ``t_exp`` the exposure time (s).

Variance of a pixel with model value ``m`` (lenstronomy ``ImageNoise.C_D_model``):

    var = sigma_bkg² + max(m, 0) / t_exp.

Noise realisations (:func:`add_noise`), pixel by pixel and independently:

    data = m + sigma_bkg * N(0, 1) + (P - lam) / t_exp,    lam = max(m, 0) * t_exp,

with ``P ~ Poisson(lam)`` the photon counts (exact Poisson shot noise; lenstronomy's
``image_util.add_poisson`` uses a Gaussian of variance ``|m| / t_exp`` instead). Where
``lam > poisson_max`` (default 1e5 counts) the shot noise is drawn as ``sqrt(lam) N(0, 1)``:
``jax.random.poisson`` (JAX 0.10.2) returns a variance biased by ~2.5% at ``lam = 1e6`` and
~45% at ``1e8`` (measured), while at ``1e5`` counts a Poisson law is Gaussian to a skewness of
0.003. Negative model pixels (possible for a fitted model) get background noise only and keep
their mean.

The paper's CAB fits use ``N_s = 30`` noise realisations of one mock (§3.2.3):
``add_noise(key, model, noise, n=30)`` draws them in one vmapped call from
``jax.random.split(key, n)``.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, PRNGKeyArray

from jaxcab._checks import as_float, check_range, is_concrete, is_int

#: HST-like background rms (photons/s/pixel) and exposure time (s) of the paper's mocks.
DEFAULT_SIGMA_BKG = 0.0058
DEFAULT_T_EXP = 1428.0


class NoiseModel(eqx.Module):
    """Background + Poisson noise. Fields: ``sigma_bkg`` (count rate per pixel, > 0),
    ``t_exp`` (s, > 0)."""

    sigma_bkg: Float[Array, ""] = eqx.field(converter=as_float, default=DEFAULT_SIGMA_BKG)
    t_exp: Float[Array, ""] = eqx.field(converter=as_float, default=DEFAULT_T_EXP)

    def __check_init__(self):
        check_range("sigma_bkg", self.sigma_bkg, 0.0, lo_open=True, owner="NoiseModel")
        check_range("t_exp", self.t_exp, 0.0, lo_open=True, owner="NoiseModel")


def _check_no_nan(name: str, value) -> None:
    if is_concrete(value) and not np.all(np.isfinite(np.asarray(value))):
        raise ValueError(f"{name} contains NaN or inf values")


def validate_data(
    data: Float[ArrayLike, "*shape"], noise_map: Float[ArrayLike, "*shape"] | None = None
) -> None:
    """Raise ``ValueError`` for non-finite data, a noise map (rms, same units) whose shape
    differs from the data's, or a noise map that is not finite and > 0."""
    data = np.asarray(data)
    _check_no_nan("data", data)
    if noise_map is not None:
        noise_map = np.asarray(noise_map)
        if noise_map.shape != data.shape:
            raise ValueError(
                f"noise map shape {noise_map.shape} does not match data shape {data.shape}"
            )
        _check_no_nan("noise map", noise_map)
        if np.any(noise_map <= 0):
            raise ValueError("noise map must be > 0 everywhere")


def variance(model: Float[ArrayLike, "*shape"], noise: NoiseModel) -> Float[Array, "*shape"]:
    """Pixel variance ``sigma_bkg² + max(model, 0) / t_exp`` (count rate²)."""
    model = jnp.asarray(model, dtype=jnp.float64)
    return noise.sigma_bkg**2 + jnp.maximum(model, 0.0) / noise.t_exp


def noise_map(model: Float[ArrayLike, "*shape"], noise: NoiseModel) -> Float[Array, "*shape"]:
    """Pixel rms ``sqrt(variance(model, noise))``."""
    return jnp.sqrt(variance(model, noise))


def _one_realisation(key, model, noise: NoiseModel, gaussian_shot_noise: bool, poisson_max):
    k_bkg, k_shot, k_gauss = jax.random.split(key, 3)
    background = noise.sigma_bkg * jax.random.normal(k_bkg, model.shape, dtype=jnp.float64)
    lam = jnp.maximum(model, 0.0) * noise.t_exp
    gauss = jnp.sqrt(lam) * jax.random.normal(k_gauss, model.shape, dtype=jnp.float64)
    if gaussian_shot_noise:
        shot = gauss
    else:
        exact = lam <= poisson_max
        counts = jax.random.poisson(k_shot, jnp.where(exact, lam, 0.0), model.shape)
        shot = jnp.where(exact, counts.astype(jnp.float64) - lam, gauss)
    return model + background + shot / noise.t_exp


def add_noise(
    key: PRNGKeyArray,
    model: Float[ArrayLike, "*shape"],
    noise: NoiseModel,
    n: int | None = None,
    *,
    gaussian_shot_noise: bool = False,
    poisson_max: float = 1e5,
) -> Float[Array, "*shape"] | Float[Array, " n *shape"]:
    """Noisy data from a noise-free ``model`` (count rate per pixel, any shape).

    ``n=None``: one realisation, shape of ``model``, from ``key``. ``n`` an int: ``n``
    independent realisations, shape ``(n, *model.shape)``; realisation ``k`` uses
    ``jax.random.split(key, n)[k]``, so the same key reproduces the same stack.
    ``gaussian_shot_noise=True`` draws all the shot noise from its Gaussian approximation
    (as lenstronomy's ``add_poisson``, but with ``max(model, 0)``). See the module docstring.
    jit-able (``n`` and the two options static).
    """
    model = jnp.asarray(model, dtype=jnp.float64)
    _check_no_nan("model", model)
    if n is not None and (not is_int(n) or n < 1):
        raise ValueError(f"n must be a positive integer or None, got {n!r}")
    return _add_noise(
        key, model, noise, None if n is None else int(n), gaussian_shot_noise, poisson_max
    )


@partial(jax.jit, static_argnums=(3, 4, 5))
def _add_noise(key, model, noise, n, gaussian_shot_noise, poisson_max):
    # compiled once per shape and options, also when called eagerly (the Poisson sampler is a
    # while loop: op-by-op it would be compiled piecewise on every new shape)
    if n is None:
        return _one_realisation(key, model, noise, gaussian_shot_noise, poisson_max)
    keys = jax.random.split(key, n)
    return jax.vmap(lambda k: _one_realisation(k, model, noise, gaussian_shot_noise, poisson_max))(
        keys
    )


def resample_residuals(
    key: PRNGKeyArray,
    residuals: Float[ArrayLike, "*shape"],
    sigma: Float[ArrayLike, "*shape"],
    n: int,
    *,
    mask: Bool[ArrayLike, "*shape"] | None = None,
) -> Float[Array, " n *shape"]:
    """``n`` new noise realisations for real data, from the residuals of an acceptable fit.

    Paper §3.2.3 (footnote): the true noise is unknown for real data, so the data residuals
    of an acceptable fit are resampled instead. Construction: the normalised residuals
    ``r = residuals / sigma`` of the pixels in ``mask`` (default: all) form a pool; every pixel
    of every realisation gets ``sigma * r*`` with ``r*`` drawn uniformly from the pool with
    replacement (a pixel bootstrap), so each realisation keeps the empirical distribution of
    the normalised residuals (tails, a chi² per pixel different from 1) and the local noise
    level ``sigma``. Pixels are drawn independently: spatial correlations of the noise (e.g.
    from drizzling) are not reproduced. New data sets are ``best_fit_model + realisation``.

    ``residuals = data - best_fit_model`` and ``sigma`` (the noise map, > 0) have one shape,
    e.g. a stack of cutouts ``(4, ny, nx)``; the result is ``(n, *shape)``. The pool is built
    eagerly (its size fixes shapes): call this outside ``jit``.
    """
    residuals = np.asarray(residuals, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    validate_data(residuals, sigma)
    if mask is None:
        mask = np.ones(residuals.shape, dtype=bool)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != residuals.shape:
        raise ValueError(f"mask shape {mask.shape} does not match residuals {residuals.shape}")
    if not mask.any():
        raise ValueError("mask selects no pixel: nothing to resample")
    if not is_int(n) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    pool = jnp.asarray(residuals[mask] / sigma[mask])
    idx = jax.random.randint(key, (int(n), *residuals.shape), 0, pool.shape[0])
    return jnp.asarray(sigma) * pool[idx]


def pixel_snr(
    signal: Float[ArrayLike, "*shape"],
    total: Float[ArrayLike, "*shape"],
    noise: NoiseModel,
) -> Float[Array, "*shape"]:
    """Per-pixel SNR of a ``signal`` in pixels of total count rate ``total`` (paper App. A):
    ``signal / sqrt(max(total, 0) / t_exp + sigma_bkg²)``. ``signal = total`` gives
    SNR_pix, ``signal`` = the arc (extended-source) contribution gives SNR_arc,pix."""
    return jnp.asarray(signal, dtype=jnp.float64) / noise_map(total, noise)


def arc_snr(
    arc: Float[ArrayLike, "*shape"],
    total: Float[ArrayLike, "*shape"],
    noise: NoiseModel,
) -> Float[Array, ""]:
    """Total SNR in the lensed arcs (paper App. A): over the pixels where
    ``SNR_arc,pix > 1``, ``S_arc / sqrt(S_tot / t_exp + sigma_bkg² N_arc)``, with ``arc`` the
    extended-source contribution and ``total`` the full noise-free model (arc + quasars)."""
    arc = jnp.asarray(arc, dtype=jnp.float64)
    total = jnp.asarray(total, dtype=jnp.float64)
    sel = pixel_snr(arc, total, noise) > 1.0
    s_arc = jnp.sum(jnp.where(sel, arc, 0.0))
    s_tot = jnp.sum(jnp.where(sel, total, 0.0))
    n_arc = jnp.sum(sel)
    return s_arc / jnp.sqrt(s_tot / noise.t_exp + noise.sigma_bkg**2 * n_arc)
