"""Elliptical Sérsic profile, in lenstronomy's ``SERSIC_ELLIPSE`` convention.

    I(x, y) = amp * exp(-b_n [(R / R_sersic)^(1/n) - 1]),   R² = q x1² + x2² / q,

with (x1, x2) the offsets from the centre rotated by ``phi`` (x1 along the major axis). R is the
"product-average" elliptical radius: the ellipse R = R_sersic has semi-axes R_sersic / sqrt(q)
and R_sersic sqrt(q), area pi R_sersic², and with the exact b_n it holds half the total flux
2 pi n e^b b^(-2n) Gamma(2n) amp R_sersic².

b_n is either the exact root of P(2n, b) = 1/2 (P the regularized lower incomplete gamma
function), so that R_sersic is exactly the half-light radius, or lenstronomy's linear fit
b_n = 1.9992 n - 0.3271 (``b_n="approx"``), which reproduces lenstronomy to rounding.

Differences from lenstronomy, on purpose: lenstronomy floors R and R_sersic at 1e-4 arcsec
(its ``_smoothing``), so within 1e-4" of the centre it returns I(R = 1e-4") instead of the true
central value amp * e^b_n; and it sets I = 0 beyond 1000 R_sersic. Here the profile is exact
everywhere, and the centre has a finite value and finite gradients (double ``where``).
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.scipy.special import gammaln
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import as_float, check_core, check_range
from jaxcab.light.base import SingleAmplitudeLight, _broadcast

_N_NEWTON = 4  # from the Ciotti & Bertin start, 3 steps already reach 1e-15 for 0.5 <= n <= 8
_N_SERIES = 48  # terms of the P(a, x) series: < 1e-14 absolute error for a <= 16, x < a


def _b_n_start(n):
    """Ciotti & Bertin (1999) asymptotic expansion of b_n (error < 2e-3 for n >= 0.5)."""
    return (
        2.0 * n
        - 1.0 / 3.0
        + 4.0 / (405.0 * n)
        + 46.0 / (25515.0 * n**2)
        + 131.0 / (1148175.0 * n**3)
        - 2194697.0 / (30690717750.0 * n**4)
    )


def _P_series(a, x):
    """Regularized lower incomplete gamma P(a, x) = x^a e^-x sum_k x^k / Gamma(a + k + 1).

    All terms are positive and, for the x ~ a - 1/3 of b_n, fall off fast, so a fixed number
    of terms is accurate to rounding. Unlike ``jax.scipy.special.gammainc`` (whose derivative
    in a has no derivative of its own) it is differentiable in a and x to any order, and it
    compiles in a fraction of the time.
    """
    k = jnp.arange(_N_SERIES, dtype=jnp.float64)
    a, x = a[..., None], x[..., None]
    return jnp.sum(jnp.exp((a + k) * jnp.log(x) - x - gammaln(a + k + 1.0)), axis=-1)


def _dP_db(a, b):
    """d P(a, b) / d b = b^(a-1) e^(-b) / Gamma(a)."""
    return jnp.exp((a - 1.0) * jnp.log(b) - b - gammaln(a))


@jax.jit
def _newton_b_n(n):
    a = 2.0 * n
    b = _b_n_start(n)
    for _ in range(_N_NEWTON):
        b = b - (_P_series(a, b) - 0.5) / _dP_db(a, b)
    return b


@jax.jit
def _db_dn(n, b):
    # implicit function theorem on P(2n, b) = 1/2: db/dn = -2 (dP/da) / (dP/db)
    a = 2.0 * n
    _, dP_da = jax.jvp(lambda a_: _P_series(a_, b), (a,), (jnp.ones_like(a),))
    return -2.0 * dP_da / _dP_db(a, b)


@jax.custom_jvp
def b_n_exact(n: Float[ArrayLike, "*shape"]) -> Float[Array, "*shape"]:
    """Exact Sérsic b_n: the root b of P(2n, b) = 1/2, i.e. Gamma(2n) = 2 gamma(2n, b).

    Newton iterations on the incomplete-gamma series from the Ciotti & Bertin start; valid
    (|P - 1/2| < 1e-13) for 0.5 <= n <= 8. The derivative comes from the implicit-function
    theorem (exact, not differentiated through the iterations) and is itself differentiable,
    so second derivatives w.r.t. n work too.
    """
    return _newton_b_n(jnp.asarray(n, dtype=jnp.float64))


@b_n_exact.defjvp
def _b_n_exact_jvp(primals, tangents):
    (n,), (dn,) = primals, tangents
    n = jnp.asarray(n, dtype=jnp.float64)
    b = b_n_exact(n)
    return b, _db_dn(n, b) * dn


def b_n_approx(n: Float[ArrayLike, "*shape"]) -> Float[Array, "*shape"]:
    """lenstronomy's b_n = 1.9992 n - 0.3271 (floored at 1e-5, as lenstronomy does)."""
    n = jnp.asarray(n, dtype=jnp.float64)
    return jnp.maximum(1.9992 * n - 0.3271, 1e-5)


class Sersic(SingleAmplitudeLight):
    """Elliptical Sérsic light profile (lenstronomy ``SERSIC_ELLIPSE`` convention).

    Fields: ``amp`` (surface brightness at R = R_sersic, flux / arcsec²; the one linear
    amplitude), ``R_sersic`` (arcsec, > 0; product-average half-light radius), ``n_sersic``
    (in [0.5, 8]), ``q`` (axis ratio, in (0, 1]), ``phi`` (rad, major-axis position angle,
    counter-clockwise from +x; lenstronomy's e1, e2 = param_util.phi_q2_ellipticity(phi, q)),
    ``center_x``, ``center_y`` (arcsec).

    ``b_n`` (static, keyword-only): ``"exact"`` (default: R_sersic is exactly the half-light
    radius) or ``"approx"`` (lenstronomy's 1.9992 n - 0.3271, to match lenstronomy's values).
    The approximation is off by 0.021 at n = 0.5 (0.6725 vs ln 2), 0.006 at n = 1 and under
    1.5e-3 (2e-4 relative) for n >= 2; the flux inside R_sersic is then up to 1% off one half.

    ``core`` (static, keyword-only, arcsec, >= 0; default 0, the Sérsic): a soft core,
    (R / R_sersic)² -> (R² + core²) / (R_sersic² + core²), that makes the cusp of n > 1/2
    smooth and keeps the profile at least ~core wide however small R_sersic gets (no
    lenstronomy equivalent; the profile changes by O(core² / R_sersic²), so use one much
    smaller than a pixel).
    """

    amp: float = eqx.field(converter=as_float)
    R_sersic: float = eqx.field(converter=as_float)
    n_sersic: float = eqx.field(converter=as_float)
    q: float = eqx.field(converter=as_float)
    phi: float = eqx.field(converter=as_float)
    center_x: float = eqx.field(converter=as_float, default=0.0)
    center_y: float = eqx.field(converter=as_float, default=0.0)
    b_n: str = eqx.field(static=True, default="exact", kw_only=True)
    core: float = eqx.field(static=True, default=0.0, kw_only=True)

    def __check_init__(self):
        if self.b_n not in ("exact", "approx"):
            raise ValueError(f"Sersic.b_n must be 'exact' or 'approx', got {self.b_n!r}")
        check_core("Sersic", self.core)
        check_range("amp", self.amp, owner="Sersic")
        check_range("R_sersic", self.R_sersic, 0.0, lo_open=True, owner="Sersic")
        check_range("n_sersic", self.n_sersic, 0.5, 8.0, owner="Sersic")
        check_range("q", self.q, 0.0, 1.0, lo_open=True, owner="Sersic")
        check_range("phi", self.phi, owner="Sersic")
        check_range("center_x", self.center_x, owner="Sersic")
        check_range("center_y", self.center_y, owner="Sersic")

    @property
    def b_n_value(self) -> Float[Array, ""]:
        """The b_n used by this profile (exact or lenstronomy's approximation)."""
        return b_n_exact(self.n_sersic) if self.b_n == "exact" else b_n_approx(self.n_sersic)

    def elliptical_radius_squared(self, x, y) -> Float[Array, "*shape"]:
        """(R / R_sersic)², with R² = q x1² + x2² / q (dimensionless)."""
        x, y = _broadcast(x, y)
        dx, dy = x - self.center_x, y - self.center_y
        c, s = jnp.cos(self.phi), jnp.sin(self.phi)
        x1 = c * dx + s * dy
        x2 = -s * dx + c * dy
        return (self.q * x1**2 + x2**2 / self.q) / self.R_sersic**2

    def _unit(self, x, y):
        u = self.elliptical_radius_squared(x, y)
        if self.core:
            # softening R_sersic too: with R² -> R² + core² alone, R_sersic << core gives a
            # peak narrower than the core (J0259's source, R_sersic = 8e-5" under a 0.01" one)
            r2 = self.R_sersic**2
            u = (u * r2 + self.core**2) / (r2 + self.core**2)
        # (R/R_s)^(1/n) = u^(1/2n): its derivative diverges at u = 0 for n > 1/2, so mask the
        # centre (value -> its limit 0, gradient there -> 0). u > 0 is safe in float64 down to
        # the smallest subnormal since 1/2n >= 1/16.
        ok = u > 0.0
        t = jnp.where(ok, jnp.where(ok, u, 1.0) ** (0.5 / self.n_sersic), 0.0)
        return jnp.exp(-self.b_n_value * (t - 1.0))

    def total_flux(self) -> Float[Array, ""]:
        """Flux integrated over the plane, 2 pi n e^b b^(-2n) Gamma(2n) amp R_sersic²."""
        n, b = self.n_sersic, self.b_n_value
        log_f = jnp.log(2.0 * jnp.pi * n) + b - 2.0 * n * jnp.log(b) + gammaln(2.0 * n)
        return self.amp * self.R_sersic**2 * jnp.exp(log_f)
