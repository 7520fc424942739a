"""Bijections between constrained parameters and unconstrained R^n, shared by the optimiser and
the sampler.

A fit's parameters are a dict of named float arrays (constrained values, in the units of the
models); a :class:`ParameterSpace` maps them to one flat unconstrained vector ``u`` and back,
one :class:`Transform` per name, and gives ``log |det d params / d u|`` for a sampler that
works in ``u`` with a prior density written on the constrained parameters.

The transforms (elementwise unless stated):

- :class:`Identity`: positions, angles (the models are periodic in them: nothing to bound),
  multipole and shear components, ``dtan_lambda_tan``;
- :class:`SignedLog`: ``x = sign * exp(u)``, a non-zero quantity of fixed sign (positive
  scales with ``sign = +1``; the signed CAB stretches keep the sign of their initial value);
- :class:`Interval`: ``x = lo + (hi - lo) sigmoid(u)`` (Sérsic index, EPL slope);
- :class:`Ellipticity`: the pair ``(e1, e2)`` with ``|e| < 1`` (last axis of length 2) from
  ``u`` in R²: ``e = tanh(|u|) u / |u|``, smooth at ``u = 0`` (series there). The axis ratio
  and angle follow from :func:`q_phi_from_ellipticity` (lenstronomy's convention
  ``|e| = (1 - q) / (1 + q)``, ``e1 + i e2 = |e| exp(2 i phi)``).

Polar conversions (``(e1, e2) -> (q, phi)``, shear and multipole components -> amplitude and
angle) use the double-``where`` pattern: finite values and gradients at 0, where the gradient
of the amplitude is 0 by symmetry; start fits away from exactly 0 (the models here do).
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

Params = dict[str, Array]


def _polar(c1, c2):
    """(|c|, atan2(c2, c1)) with finite values and gradients at c = 0 (double where)."""
    r2 = c1**2 + c2**2
    ok = r2 > 1e-300
    r = jnp.where(ok, jnp.sqrt(jnp.where(ok, r2, 1.0)), 0.0)
    ang = jnp.arctan2(jnp.where(ok, c2, 0.0), jnp.where(ok, c1, 1.0))
    return r, ang


def q_phi_from_ellipticity(e: Float[ArrayLike, "*b 2"]) -> tuple[Array, Array]:
    """Axis ratio ``q = (1 - |e|) / (1 + |e|)`` in (0, 1] and position angle
    ``phi = atan2(e2, e1) / 2`` (rad) of ellipticity components ``e`` (last axis)."""
    e = jnp.asarray(e, jnp.float64)
    r, ang = _polar(e[..., 0], e[..., 1])
    return (1.0 - r) / (1.0 + r), 0.5 * ang


def ellipticity_from_q_phi(q: ArrayLike, phi: ArrayLike) -> Array:
    """Inverse of :func:`q_phi_from_ellipticity`: ``(e1, e2)`` on a new last axis."""
    q, phi = jnp.asarray(q, jnp.float64), jnp.asarray(phi, jnp.float64)
    r = (1.0 - q) / (1.0 + q)
    return jnp.stack([r * jnp.cos(2.0 * phi), r * jnp.sin(2.0 * phi)], axis=-1)


def amplitude_angle(c: Float[ArrayLike, "*b 2"], m: int) -> tuple[Array, Array]:
    """``(a, phi)`` with ``c = a (cos m phi, sin m phi)``, ``a >= 0``, phi in (-pi/m, pi/m]:
    external shear (m = 2) and multipole components."""
    c = jnp.asarray(c, jnp.float64)
    r, ang = _polar(c[..., 0], c[..., 1])
    return r, ang / m


def components(a: ArrayLike, phi: ArrayLike, m: int) -> Array:
    """Inverse of :func:`amplitude_angle`: ``a (cos m phi, sin m phi)`` on a new last axis."""
    a, phi = jnp.asarray(a, jnp.float64), jnp.asarray(phi, jnp.float64)
    return jnp.stack([a * jnp.cos(m * phi), a * jnp.sin(m * phi)], axis=-1)


# ------------------------------------------------------------------------------ transforms
class Transform:
    """A bijection ``forward: R^shape -> constrained``; ``inverse`` and the log-determinant
    ``log_det_jacobian(u) = sum log |d forward / d u|`` (a scalar, over all elements).
    Subclasses are frozen dataclasses (hashable: static configuration of a jit), or
    equinox modules whose array fields are traced (:class:`SignedLog`)."""

    def forward(self, u: Array) -> Array:
        raise NotImplementedError

    def inverse(self, x: Array) -> Array:
        raise NotImplementedError

    def log_det_jacobian(self, u: Array) -> Array:
        raise NotImplementedError

    def check(self, name: str, x: np.ndarray) -> None:
        """Raise ``ValueError`` if the concrete value ``x`` is outside the domain."""
        if not np.all(np.isfinite(x)):
            raise ValueError(f"parameter {name!r} must be finite, got {x.tolist()!r}")


@dataclasses.dataclass(frozen=True)
class Identity(Transform):
    """``x = u``."""

    def forward(self, u):
        return u

    def inverse(self, x):
        return x

    def log_det_jacobian(self, u):
        return jnp.zeros(())


class SignedLog(eqx.Module, Transform):
    """``x = sign * exp(u)``: non-zero values of a fixed sign. ``sign``: +1.0, -1.0, a tuple
    of them (one per element of the parameter, flattened; static), or an array of them
    (traced: models that differ only in their signs share one compiled fit)."""

    sign: float | tuple[float, ...] | Array = 1.0

    def _sign(self):
        return jnp.asarray(self.sign, jnp.float64)

    def forward(self, u):
        return self._sign() * jnp.exp(u)

    def inverse(self, x):
        return jnp.log(x * self._sign())

    def log_det_jacobian(self, u):
        return jnp.sum(u)

    def check(self, name, x):
        super().check(name, x)
        if isinstance(self.sign, jax.core.Tracer):
            return
        s = np.broadcast_to(np.asarray(self.sign, float), np.shape(x))
        if np.any(x * s <= 0):
            raise ValueError(
                f"parameter {name!r} must be non-zero with sign {self.sign!r}, got {x.tolist()!r}"
            )


def Positive() -> SignedLog:  # noqa: N802 (a transform constructor, like the classes)
    """``x = exp(u) > 0``."""
    return SignedLog(1.0)


@dataclasses.dataclass(frozen=True)
class Interval(Transform):
    """``x = lo + (hi - lo) sigmoid(u)`` in the open interval (lo, hi)."""

    lo: float
    hi: float

    def __post_init__(self):
        if not (np.isfinite(self.lo) and np.isfinite(self.hi) and self.hi > self.lo):
            raise ValueError(f"Interval needs finite lo < hi, got {self.lo}, {self.hi}")

    def forward(self, u):
        return self.lo + (self.hi - self.lo) * jax.nn.sigmoid(u)

    def inverse(self, x):
        p = (x - self.lo) / (self.hi - self.lo)
        return jnp.log(p) - jnp.log1p(-p)

    def log_det_jacobian(self, u):
        return jnp.sum(
            np.log(self.hi - self.lo) + jax.nn.log_sigmoid(u) + jax.nn.log_sigmoid(-u)
        )

    def check(self, name, x):
        super().check(name, x)
        if np.any(x <= self.lo) or np.any(x >= self.hi):
            raise ValueError(
                f"parameter {name!r} must lie in ({self.lo}, {self.hi}), got {x.tolist()!r}"
            )


def _tanh_r_over_r(r2):
    """tanh(r) / r from r² (series below r = 1e-3, where the quotient loses digits)."""
    small = r2 < 1e-6
    r2s = jnp.where(small, 1.0, r2)
    rs = jnp.sqrt(r2s)
    return jnp.where(small, 1.0 - r2 / 3.0 + 2.0 * r2**2 / 15.0, jnp.tanh(rs) / rs)


@dataclasses.dataclass(frozen=True)
class Ellipticity(Transform):
    """``(e1, e2)`` on the last axis (length 2) with ``|e| < 1``: ``e = tanh(|u|) u / |u|``."""

    def forward(self, u):
        f = _tanh_r_over_r(jnp.sum(u**2, axis=-1))
        return u * f[..., None]

    def inverse(self, x):
        r2 = jnp.sum(x**2, axis=-1)
        small = r2 < 1e-12
        r = jnp.sqrt(jnp.where(small, 1.0, r2))
        g = jnp.where(small, 1.0 + r2 / 3.0, jnp.arctanh(r) / r)  # atanh(r) / r
        return x * g[..., None]

    def log_det_jacobian(self, u):
        # radial map r -> tanh r in 2-D polar coordinates: det = sech²(r) tanh(r) / r
        r2 = jnp.sum(u**2, axis=-1)
        small = r2 < 1e-6
        r = jnp.sqrt(jnp.where(small, 1.0, r2))
        log_sech2 = jnp.where(small, -r2, 2.0 * (np.log(2.0) - r - jax.nn.softplus(-2.0 * r)))
        return jnp.sum(log_sech2 + jnp.log(_tanh_r_over_r(r2)))

    def check(self, name, x):
        super().check(name, x)
        if np.shape(x)[-1:] != (2,):
            raise ValueError(f"parameter {name!r} needs a last axis of 2 (e1, e2), got {x.shape}")
        if np.any(np.sum(x**2, axis=-1) >= 1.0):
            raise ValueError(f"parameter {name!r}: |e| must be < 1, got {x.tolist()!r}")


# ------------------------------------------------------------------------- parameter space
class ParameterSpace(eqx.Module):
    """Named parameters <-> one flat unconstrained vector.

    ``names`` (sorted), ``shapes`` and ``transforms`` per name. :meth:`to_unconstrained`
    validates and flattens a dict of constrained values; :meth:`to_constrained` is its
    inverse (traceable, vmappable); :meth:`log_det_jacobian` is
    ``log |det d params / d u|`` summed over all parameters.
    """

    names: tuple[str, ...] = eqx.field(static=True)
    shapes: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    # not static: a SignedLog may hold its signs as an array (traced); the other transforms
    # are hashable dataclasses, static leaves of a filter_jit
    transforms: tuple[Transform, ...]

    @classmethod
    def create(
        cls, transforms: Mapping[str, Transform], shapes: Mapping[str, tuple[int, ...]]
    ) -> ParameterSpace:
        if set(transforms) != set(shapes):
            raise ValueError(
                f"transforms and shapes name different parameters: {sorted(transforms)} vs "
                f"{sorted(shapes)}"
            )
        names = tuple(sorted(transforms))
        return cls(names, tuple(tuple(shapes[n]) for n in names),
                   tuple(transforms[n] for n in names))

    @property
    def sizes(self) -> tuple[int, ...]:
        return tuple(int(np.prod(s, dtype=int)) for s in self.shapes)

    @property
    def size(self) -> int:
        """Length of the unconstrained vector."""
        return sum(self.sizes)

    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, n in zip(self.names, self.sizes, strict=True):
            out[name] = slice(start, start + n)
            start += n
        return out

    def _check_keys(self, params: Mapping[str, ArrayLike]) -> None:
        if set(params) != set(self.names):
            missing = sorted(set(self.names) - set(params))
            extra = sorted(set(params) - set(self.names))
            raise ValueError(f"parameters do not match the model: missing {missing}, "
                             f"unknown {extra}")

    def validate(self, params: Mapping[str, ArrayLike]) -> None:
        """Raise ``ValueError`` naming the first parameter of wrong shape or out of domain."""
        self._check_keys(params)
        for name, shape, tr in zip(self.names, self.shapes, self.transforms, strict=True):
            x = np.asarray(params[name], dtype=float)
            if x.shape != shape:
                raise ValueError(f"parameter {name!r} must have shape {shape}, got {x.shape}")
            tr.check(name, x)

    def to_unconstrained(self, params: Mapping[str, ArrayLike]) -> Float[Array, " n"]:
        """Flat unconstrained vector of a dict of constrained values (validated if concrete)."""
        if all(not isinstance(v, jax.core.Tracer) for v in params.values()):
            self.validate(params)
        else:
            self._check_keys(params)
        parts = [
            jnp.ravel(tr.inverse(jnp.asarray(params[n], jnp.float64)))
            for n, tr in zip(self.names, self.transforms, strict=True)
        ]
        return jnp.concatenate(parts)

    def split(self, u: Float[Array, " n"]) -> Params:
        """The flat vector cut into named unconstrained arrays (no transform)."""
        return {n: u[sl].reshape(shape)
                for (n, sl), shape in zip(self.slices().items(), self.shapes, strict=True)}

    def to_constrained(self, u: Float[Array, " n"]) -> Params:
        """Dict of constrained values of the flat unconstrained vector ``u``."""
        parts = self.split(u)
        return {n: tr.forward(parts[n]) for n, tr in zip(self.names, self.transforms,
                                                         strict=True)}

    def log_det_jacobian(self, u: Float[Array, " n"]) -> Float[Array, ""]:
        """``log |det d params / d u|`` (for a density on the constrained parameters)."""
        parts = self.split(u)
        return sum((tr.log_det_jacobian(parts[n])
                    for n, tr in zip(self.names, self.transforms, strict=True)), jnp.zeros(()))
