"""Validation of parameters at the boundary (construction, outside jit).

Checks run only on concrete values: inside ``jit``/``vmap``/``grad`` the fields are tracers
and are left alone, so a model rebuilt by a transform is never re-validated.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def as_float(value) -> jax.Array:
    """Converter for model fields: a float64 JAX array (tracers pass through)."""
    if isinstance(value, jax.core.Tracer):
        return value
    return jnp.asarray(value, dtype=jnp.float64)


def is_concrete(value) -> bool:
    return not isinstance(value, jax.core.Tracer)


def is_int(value) -> bool:
    """A Python or numpy integer, not a bool."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def check_range(
    name: str,
    value,
    lo: float = -np.inf,
    hi: float = np.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    owner: str = "",
) -> None:
    """Raise ``ValueError`` unless every element of ``value`` is finite and in the range.

    ``lo_open``/``hi_open`` make the bound exclusive. Tracers are skipped.
    """
    if not is_concrete(value):
        return
    v = np.asarray(value, dtype=float)
    where = f"{owner}.{name}" if owner else name
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{where} must be finite, got {value!r}")
    lo_ok = np.all(v > lo) if lo_open else np.all(v >= lo)
    hi_ok = np.all(v < hi) if hi_open else np.all(v <= hi)
    if not (lo_ok and hi_ok):
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        raise ValueError(
            f"{where} must lie in {left}{lo}, {hi}{right}, got {np.asarray(value).tolist()!r}"
        )


def check_finite(owner: str, **values) -> None:
    """Raise ``ValueError`` naming the first non-finite concrete value."""
    for name, value in values.items():
        check_range(name, value, owner=owner)


def safe_sqrt(x: jax.Array, floor: float = 1e-30) -> jax.Array:
    """sqrt with a finite gradient at 0 (double-``where``): returns 0 where x <= floor."""
    ok = x > floor
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, 1.0)), 0.0)
