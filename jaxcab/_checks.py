"""Validation of parameters at the boundary (construction, outside jit).

Checks run only on concrete values: inside ``jit``/``vmap``/``grad`` the fields are tracers
and are left alone, so a model rebuilt by a transform is never re-validated.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np


def as_float(value) -> jax.Array:
    """Converter for model fields: a float64 JAX array (tracers pass through).

    Raises ``TypeError`` for strings, booleans and complex or non-numeric arrays (``'1.5'``
    and ``True`` are not numbers here).
    """
    if isinstance(value, jax.core.Tracer):
        return value
    if isinstance(value, str | bytes | bool | np.bool_):
        raise TypeError(f"expected a real number or array, got {type(value).__name__} {value!r}")
    kind = np.asarray(value).dtype.kind if not isinstance(value, jax.Array) else value.dtype.kind
    if kind not in "iuf":
        raise TypeError(
            f"expected a real number or array (int or float), got dtype kind {kind!r}: {value!r}"
        )
    return jnp.asarray(value, dtype=jnp.float64)


def check_bool(value, name: str) -> bool:
    """``value`` as a Python bool; ``TypeError`` naming ``name`` unless it is True or False
    (a NumPy bool too; not 0, 1 or a string)."""
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_field_shapes(module, owner: str) -> None:
    """Raise ``ValueError`` unless the concrete array fields of ``module`` share one shape.

    All scalars is the usual case; a batch (every field with the same shape, as built by
    ``NFW.from_m200`` or ``CurvedArcSIS.from_lens`` with arrays) is allowed deliberately.
    A mix (``theta_E=[1, 2]`` with scalar others) is refused. Traced fields are skipped.
    """
    shapes = {}
    for f in dataclasses.fields(module):
        if f.metadata.get("static", False):
            continue
        v = getattr(module, f.name, None)
        if isinstance(v, jax.Array) and is_concrete(v):
            shapes[f.name] = tuple(v.shape)
    if len(set(shapes.values())) > 1:
        listed = ", ".join(f"{k} {s}" for k, s in shapes.items())
        raise ValueError(
            f"{owner}: parameters must all be scalars (or all share one batch shape), got "
            f"{listed}"
        )


def check_core(owner: str, core) -> None:
    """``ValueError`` unless a profile's static ``core`` is a finite real number >= 0."""
    ok = isinstance(core, int | float) and not isinstance(core, bool)
    if not ok or not (0.0 <= core < float("inf")):
        raise ValueError(f"{owner}.core must be a finite number >= 0 (arcsec), got {core!r}")


def not_centre(r2: jax.Array, tiny: float = 0.0) -> jax.Array:
    """Mask ``r2 > tiny`` for the double-``where`` at a profile centre, True for NaN.

    ``r2 > 0`` is False for NaN, which would take a NaN coordinate for the centre and return
    a finite value; with this mask a NaN coordinate propagates to a NaN result.
    """
    return ~(r2 <= tiny)


def nan_unless(valid: jax.Array, *values: jax.Array) -> tuple[jax.Array, ...]:
    """``values`` where ``valid`` holds, NaN elsewhere (parameter domains under ``jit``)."""
    return tuple(jnp.where(valid, v, jnp.nan) for v in values)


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
