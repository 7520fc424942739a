"""Elliptical power law (EPL, a.k.a. PEMD), after Tessore & Metcalf (2015, A&A 580, A79).

Convergence (paper Eq. EPL), in coordinates (x1, x2) rotated by ``phi`` so x1 lies along the
major axis::

    kappa = (2 - t) / 2 * (theta_E / sqrt(q x1² + x2² / q))^t

which is lenstronomy's ``EPL`` with ``gamma = t + 1`` and the same theta_E (lenstronomy writes
it with b = theta_E sqrt(q) and R = sqrt(q² x1² + x2²), b / R being the same ratio).

Deflection (Tessore & Metcalf Eqs. 22-23, 29), complex in the major-axis frame,
Z = q x1 + i x2 = R e^{i varphi}::

    alpha = 2 / (1 + q) (b / R)^t Z 2F1(1, t/2; 2 - t/2; -f e^{2 i varphi}),  f = (1-q)/(1+q)

The hypergeometric series sum_n a_n e^{2 i n varphi}, a_n = a_{n-1} (-f)(2n-2+t)/(2n+2-t), is
summed by a real Clenshaw recurrence on cos/sin 2 varphi (3 flops a term) over at most
:data:`N_TERMS` terms, in chunks of 12 from the top: chunks whose tail bound is below 1e-17
are skipped (``lax.cond`` on the scalar q; see :func:`_fourier_sum`), so q = 0.75 sums 25
terms, q = 0.5 49, q = 0.2 all 108. |a_n| ~ f^n n^(t-2), so the worst case is the smallest q.
At q = 0.2 (f = 2/3), N_TERMS = 108 vs 400 terms: value 2e-16, first derivatives 1.3e-15,
d²/dq² 4e-15 (relative), below the ~1e-14 rounding error of the derivatives against mpmath;
for q < 0.2 the truncation error grows like f^108.

Derivatives: the deflection carries a custom JVP. Its derivative in position is the closed form
d alpha / d theta = [[kappa + g1, g2], [g2, kappa - g1]] with, in complex form and polar
coordinates z = x1 + i x2 = r e^{i theta} (T&M Eq. 17, corrected in the erratum)
g1 + i g2 = (1 - t) alpha e^{i theta} / r - kappa e^{2 i theta}, so the autodiff Hessian costs
about one deflection; the derivative in theta_E is t alpha / theta_E; derivatives in t and q
differentiate the series. Tests check the rule against plain autodiff of the series.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import lax
from jax.custom_derivatives import SymbolicZero
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import as_float, check_range, nan_unless, not_centre
from jaxcab.mass.base import LensProfile, _broadcast

N_TERMS = 108
"""Number of terms of the hypergeometric series (see the module docstring)."""

Q_MIN = 0.2
"""Smallest axis ratio accepted at construction: below it the fixed series is off (11% at
q = 0.01), so ``EPL(q=0.1)`` raises ``ValueError``."""

_CHUNK = 12
"""Terms per chunk of the adaptive series (see :func:`_fourier_sum`)."""

_TAIL_TOL = 1e-17
"""Absolute bound on the dropped tail of the series (whose sum is >= ~0.5)."""


def _coefficients(t, q, n_terms: int):
    """a_n, n = 0..n_terms-1, of 2F1(1, t/2; 2-t/2; w) in powers of e^{2 i varphi}."""
    f = (1.0 - q) / (1.0 + q)
    k = jnp.arange(1, n_terms, dtype=jnp.float64)
    ratios = -f * (2.0 * k - 2.0 + t) / (2.0 * k + 2.0 - t)
    # cumprod differentiates without division, so f = 0 (q = 1) is safe
    return jnp.concatenate([jnp.ones((1,), jnp.float64), jnp.cumprod(ratios)])


def _fourier_sum(a, cos2, sin2, f):
    """(Re, Im) of sum_n a_n e^{i n 2varphi} by Clenshaw's recurrence on cos(2 varphi).

    The terms n >= 1 run in chunks of :data:`_CHUNK` (a ``lax.scan`` from the top down); a
    chunk starting at n0 is skipped (``lax.cond``: no work for a scalar ``q``; under a vmap
    over ``q`` both branches run) when it and every chunk above it satisfy
    |a_{n0-2}| n0² < :data:`_TAIL_TOL` (1 - f): the tail bound |a_{n0}| / (1 - f)
    (|a_n / a_{n-1}| < f) with room for the first and second derivatives in q
    (d^k a_n / df^k ~ n^k a_{n-k}). Skipped chunks leave the Clenshaw carry exactly zero."""
    two_c = 2.0 * cos2
    n = a.shape[0]
    n_chunks = -(-(n - 1) // _CHUNK)
    pad = n_chunks * _CHUNK - (n - 1)
    chunks = jnp.concatenate([a[1:], jnp.zeros((pad,), a.dtype)]).reshape(n_chunks, _CHUNK)
    lo = 1 + _CHUNK * jnp.arange(n_chunks)
    bound = jnp.abs(a[jnp.maximum(lo - 2, 0)]) * lo.astype(jnp.float64) ** 2
    neglig = (bound < _TAIL_TOL * (1.0 - f)) & (lo > 1)
    skip = jnp.flip(jnp.cumprod(jnp.flip(neglig.astype(jnp.int32)))) > 0  # all above too

    def run(carry, coeffs):
        b1, b2 = carry
        for k in range(_CHUNK - 1, -1, -1):
            b1, b2 = coeffs[k] + two_c * b1 - b2, b1
        return b1, b2

    def chunk(carry, inputs):
        coeffs, skip_it = inputs
        return lax.cond(skip_it, lambda c: c, lambda c: run(c, coeffs), carry), None

    zero = jnp.zeros_like(cos2)
    (b1, b2), _ = lax.scan(chunk, (zero, zero), (chunks[::-1], skip[::-1]))
    return a[0] + cos2 * b1 - b2, sin2 * b1


def _power_ratio(theta_E, q, R2):
    """log(b / R) with b = theta_E sqrt(q), R² = R2 = q² x1² + x2²."""
    return jnp.log(theta_E) + 0.5 * jnp.log(q) - 0.5 * jnp.log(R2)


def _alpha_major_series(x1, x2, theta_E, t, q, n_terms: int = N_TERMS):
    """Deflection in the major-axis frame by the truncated series (plain autodiff)."""
    qx = q * x1
    R2 = qx * qx + x2 * x2
    ok = not_centre(R2)  # NaN coordinates propagate (not taken for the centre)
    R2s = jnp.where(ok, R2, 1.0)
    cos2 = (qx * qx - x2 * x2) / R2s
    sin2 = 2.0 * qx * x2 / R2s
    f = (1.0 - q) / (1.0 + q)
    re_s, im_s = _fourier_sum(_coefficients(t, q, n_terms), cos2, sin2, f)
    pref = 2.0 / (1.0 + q) * jnp.exp(t * _power_ratio(theta_E, q, R2s))
    a1 = pref * (qx * re_s - x2 * im_s)
    a2 = pref * (qx * im_s + x2 * re_s)
    return jnp.where(ok, a1, 0.0), jnp.where(ok, a2, 0.0)


def _kappa_major(x1, x2, theta_E, t, q):
    """(kappa, ok) in the major-axis frame; kappa is a finite placeholder where not ok (centre)."""
    R2 = (q * x1) ** 2 + x2**2
    ok = not_centre(R2)
    R2s = jnp.where(ok, R2, 1.0)
    kappa = 0.5 * (2.0 - t) * jnp.exp(t * _power_ratio(theta_E, q, R2s))
    return kappa, ok


@jax.custom_jvp
def _alpha_major(x1, x2, theta_E, t, q):
    return _alpha_major_series(x1, x2, theta_E, t, q)


def _is_zero(tangent) -> bool:
    return isinstance(tangent, SymbolicZero)


def _alpha_major_jvp(primals, tangents):
    x1, x2, theta_E, t, q = primals
    dx1, dx2, dtheta, dt, dq = tangents
    a1, a2 = _alpha_major(x1, x2, theta_E, t, q)
    d1 = jnp.zeros_like(a1)
    d2 = jnp.zeros_like(a2)
    # Derivatives in t and q: per-point sensitivities G by forward mode (unit tangents), so the
    # tangent is G dt, cheap to transpose; a tangent linear through the series scan would make
    # reverse mode store every term (measured 10x slower). One jvp per parameter measured
    # faster than a vmapped pair.
    for i, dp in ((3, dt), (4, dq)):
        if _is_zero(dp):
            continue

        def series(p, i=i):
            args = list(primals)
            args[i] = p
            return _alpha_major_series(*args)

        _, (g1, g2) = jax.jvp(series, (primals[i],), (jnp.ones_like(primals[i]),))
        d1 = d1 + g1 * dp
        d2 = d2 + g2 * dp
    if not _is_zero(dtheta):
        scale = t * dtheta / theta_E
        d1 = d1 + scale * a1
        d2 = d2 + scale * a2
    if not (_is_zero(dx1) and _is_zero(dx2)):
        dx1 = jnp.zeros_like(x1) if _is_zero(dx1) else dx1
        dx2 = jnp.zeros_like(x2) if _is_zero(dx2) else dx2
        kappa, ok = _kappa_major(x1, x2, theta_E, t, q)
        r2 = jnp.where(ok, x1 * x1 + x2 * x2, 1.0)
        # gamma = (1 - t) alpha z / r² - kappa z² / r², z = x1 + i x2
        g1 = ((1.0 - t) * (a1 * x1 - a2 * x2) - kappa * (x1 * x1 - x2 * x2)) / r2
        g2 = ((1.0 - t) * (a1 * x2 + a2 * x1) - kappa * (2.0 * x1 * x2)) / r2
        f11 = jnp.where(ok, kappa + g1, 0.0)
        f22 = jnp.where(ok, kappa - g1, 0.0)
        f12 = jnp.where(ok, g2, 0.0)
        d1 = d1 + f11 * dx1 + f12 * dx2
        d2 = d2 + f12 * dx1 + f22 * dx2
    return (a1, a2), (d1, d2)


_alpha_major.defjvp(_alpha_major_jvp, symbolic_zeros=True)


def _modulus_angle(c1, c2):
    """(|c|, arg(c) / 2) of c = c1 + i c2, with finite gradients at c = 0 (double where)."""
    c1, c2 = jnp.asarray(c1, jnp.float64), jnp.asarray(c2, jnp.float64)
    r2 = c1 * c1 + c2 * c2
    ok = r2 > 0.0
    r = jnp.where(ok, jnp.sqrt(jnp.where(ok, r2, 1.0)), 0.0)
    ang = 0.5 * jnp.arctan2(jnp.where(ok, c2, 0.0), jnp.where(ok, c1, 1.0))
    return r, ang


def _q_phi(e1, e2):
    c, phi = _modulus_angle(e1, e2)
    return (1.0 - c) / (1.0 + c), phi


class EPL(LensProfile):
    """Elliptical power-law mass profile (paper Eq. EPL; Tessore & Metcalf 2015).

    Fields (scalars; stack several with :func:`jaxcab.mass.base.stack`):

    - ``theta_E``: Einstein radius (arcsec, > 0), lenstronomy's convention;
    - ``t``: slope of the convergence, kappa ∝ R^-t, in (0, 2); t = 1 is the SIE;
      lenstronomy's ``gamma`` is t + 1;
    - ``q``: axis ratio minor/major, in [0.2, 1] (:data:`Q_MIN`), where the series is
      converged to float64 precision (see :data:`N_TERMS`);
    - ``phi``: position angle of the major axis (rad, counter-clockwise from +x);
    - ``center_x``, ``center_y``: centre (arcsec).

    Exactly at the centre the deflection, potential and Hessian are set to 0 and the
    convergence to +inf; values and gradients stay finite there (double ``where``). NaN
    coordinates give NaN. Under ``jit`` (traced fields, not validated) theta_E <= 0, t outside
    (0, 2) or q <= 0 give NaN; 0 < q < 0.2 is evaluated, less accurately; q > 1 is the
    analytic continuation of the series, which is exactly the ellipse of axis ratio 1/q
    turned by 90 degrees (a test checks it).
    """

    theta_E: float = eqx.field(converter=as_float)
    t: float = eqx.field(converter=as_float)
    q: float = eqx.field(converter=as_float)
    phi: float = eqx.field(converter=as_float)
    center_x: float = eqx.field(converter=as_float, default=0.0)
    center_y: float = eqx.field(converter=as_float, default=0.0)

    def __check_init__(self):
        check_range("theta_E", self.theta_E, 0.0, lo_open=True, owner="EPL")
        check_range("t", self.t, 0.0, 2.0, lo_open=True, hi_open=True, owner="EPL")
        check_range("q", self.q, Q_MIN, 1.0, owner="EPL")
        check_range("phi", self.phi, owner="EPL")
        check_range("center_x", self.center_x, owner="EPL")
        check_range("center_y", self.center_y, owner="EPL")

    def _params(self):
        """(theta_E, t, q), NaN outside their domain (the check for traced fields)."""
        valid = (self.theta_E > 0.0) & (self.t > 0.0) & (self.t < 2.0) & (self.q > 0.0)
        return nan_unless(valid, self.theta_E, self.t, self.q)

    @classmethod
    def from_ellipticity(
        cls,
        theta_E: ArrayLike,
        t: ArrayLike,
        e1: ArrayLike,
        e2: ArrayLike,
        center_x: ArrayLike = 0.0,
        center_y: ArrayLike = 0.0,
    ) -> EPL:
        """The EPL with lenstronomy's ellipticity ``(e1, e2)``: q = (1 - |e|) / (1 + |e|),
        phi = arg(e1 + i e2) / 2 (``param_util.ellipticity2phi_q``). Traceable (jit, grad,
        vmap; finite gradients at e = 0); |e| must be < 1."""
        q, phi = _q_phi(e1, e2)
        return cls(theta_E, t, q, phi, center_x, center_y)

    @property
    def ellipticity(self) -> tuple[Array, Array]:
        """lenstronomy's ``(e1, e2)`` = (1 - q)/(1 + q) (cos 2phi, sin 2phi)."""
        c = (1.0 - self.q) / (1.0 + self.q)
        return c * jnp.cos(2.0 * self.phi), c * jnp.sin(2.0 * self.phi)

    def _to_major(self, x, y):
        x, y = _broadcast(x, y)
        c, s = jnp.cos(self.phi), jnp.sin(self.phi)
        dx, dy = x - self.center_x, y - self.center_y
        return c, s, c * dx + s * dy, -s * dx + c * dy

    def deflection(
        self, x: Float[ArrayLike, "*shape"], y: Float[ArrayLike, "*shape"]
    ) -> tuple[Float[Array, "*shape"], Float[Array, "*shape"]]:
        """Deflection (alpha_x, alpha_y) in arcsec at image-plane points (arcsec)."""
        c, s, x1, x2 = self._to_major(x, y)
        a1, a2 = _alpha_major(x1, x2, *self._params())
        return c * a1 - s * a2, s * a1 + c * a2

    def potential(
        self, x: Float[ArrayLike, "*shape"], y: Float[ArrayLike, "*shape"]
    ) -> Float[Array, "*shape"]:
        """Lensing potential psi = (x1 alpha_1 + x2 alpha_2) / (2 - t) (arcsec², T&M Eq. 15)."""
        _, _, x1, x2 = self._to_major(x, y)
        a1, a2 = _alpha_major(x1, x2, *self._params())
        return (x1 * a1 + x2 * a2) / (2.0 - self._params()[1])

    def convergence(
        self, x: Float[ArrayLike, "*shape"], y: Float[ArrayLike, "*shape"]
    ) -> Float[Array, "*shape"]:
        """Convergence kappa (closed form); +inf exactly at the centre."""
        _, _, x1, x2 = self._to_major(x, y)
        kappa, ok = _kappa_major(x1, x2, *self._params())
        return jnp.where(ok, kappa, jnp.inf)
