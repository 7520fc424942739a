"""The lens protocol and its composition.

A lens is an ``equinox.Module`` whose fields are its parameters. It provides
``deflection(x, y) -> (alpha_x, alpha_y)`` (arcsec, arrays broadcast to the shape of x and y);
``potential(x, y)`` (arcsec²) where a closed form exists; ``convergence(x, y)``
(dimensionless), which falls back to half the trace of the autodiff Hessian.

Lenses compose by ``+`` into a :class:`CompositeLens`. Identical profiles can be stacked into
one :class:`StackedLens` (parameters with a leading axis) whose deflection is a ``vmap``-sum.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import check_field_shapes


def _broadcast(x: ArrayLike, y: ArrayLike) -> tuple[Array, Array]:
    x = jnp.asarray(x, dtype=jnp.float64)
    y = jnp.asarray(y, dtype=jnp.float64)
    return jnp.broadcast_arrays(x, y)


def _hessian_by_autodiff(lens: LensProfile, x: ArrayLike, y: ArrayLike):
    """(f_xx, f_xy, f_yx, f_yy) with f_ij = d alpha_i / d theta_j, by forward-mode autodiff.

    Jitted (keyed on the lens structure and the input shapes; coordinates are made arrays
    first so that new values do not recompile) so that eager calls skip op-by-op dispatch.
    """
    x, y = _broadcast(x, y)
    return _hessian_jit(lens, x, y)


@eqx.filter_jit
def _hessian_jit(lens: LensProfile, x: Array, y: Array):
    shape = x.shape

    def alpha(p):
        ax, ay = lens.deflection(p[0], p[1])
        return jnp.stack([ax, ay])

    jac = jax.vmap(jax.jacfwd(alpha))(jnp.stack([x.ravel(), y.ravel()], axis=-1))
    return (
        jac[:, 0, 0].reshape(shape),
        jac[:, 0, 1].reshape(shape),
        jac[:, 1, 0].reshape(shape),
        jac[:, 1, 1].reshape(shape),
    )


class LensProfile(eqx.Module):
    """Abstract lens. Subclasses are final modules; their fields are the parameters.

    Concrete parameter fields must all be scalars, or all share one batch shape
    (``ValueError`` otherwise); equinox runs this check for every subclass.
    """

    def __check_init__(self):
        check_field_shapes(self, type(self).__name__)

    @abc.abstractmethod
    def deflection(
        self, x: Float[ArrayLike, "*shape"], y: Float[ArrayLike, "*shape"]
    ) -> tuple[Float[Array, "*shape"], Float[Array, "*shape"]]:
        """Reduced deflection (alpha_x, alpha_y) in arcsec at image-plane points (arcsec)."""

    def potential(
        self, x: Float[ArrayLike, "*shape"], y: Float[ArrayLike, "*shape"]
    ) -> Float[Array, "*shape"]:
        """Lensing potential (arcsec²)."""
        raise NotImplementedError(f"{type(self).__name__} has no closed-form potential")

    def convergence(
        self, x: Float[ArrayLike, "*shape"], y: Float[ArrayLike, "*shape"]
    ) -> Float[Array, "*shape"]:
        """Convergence kappa; default: half the trace of the autodiff Hessian."""
        f_xx, _, _, f_yy = _hessian_by_autodiff(self, x, y)
        return 0.5 * (f_xx + f_yy)

    def __add__(self, other: LensProfile) -> CompositeLens:
        if not isinstance(other, LensProfile):
            return NotImplemented
        left = self.components if isinstance(self, CompositeLens) else (self,)
        right = other.components if isinstance(other, CompositeLens) else (other,)
        return CompositeLens(left + right)


class CompositeLens(LensProfile):
    """Sum of lenses on one plane (deflections, potentials and convergences add)."""

    components: tuple[LensProfile, ...]

    def __check_init__(self):
        if len(self.components) == 0:
            raise ValueError("CompositeLens needs at least one component")
        for c in self.components:
            if not isinstance(c, LensProfile):
                raise ValueError(f"CompositeLens components must be lenses, got {type(c)}")

    def deflection(self, x, y):
        x, y = _broadcast(x, y)
        ax = jnp.zeros_like(x)
        ay = jnp.zeros_like(y)
        for c in self.components:
            dx, dy = c.deflection(x, y)
            ax, ay = ax + dx, ay + dy
        return ax, ay

    def potential(self, x, y):
        x, y = _broadcast(x, y)
        return sum((c.potential(x, y) for c in self.components), jnp.zeros_like(x))

    def convergence(self, x, y):
        x, y = _broadcast(x, y)
        return sum((c.convergence(x, y) for c in self.components), jnp.zeros_like(x))

    def __len__(self) -> int:
        return len(self.components)

    def __getitem__(self, i: int) -> LensProfile:
        return self.components[i]


class StackedLens(LensProfile):
    """``n`` profiles of one type whose parameters carry a leading axis of length ``n``.

    Build it with :func:`stack`; its deflection is the sum of the ``n`` profiles, evaluated
    by ``vmap`` over the leading axis (one compiled kernel, no Python loop).
    """

    profiles: LensProfile

    def _map(self, method: str, x, y):
        x, y = _broadcast(x, y)
        return jax.vmap(lambda p: getattr(p, method)(x, y))(self.profiles)

    def deflection(self, x, y):
        ax, ay = self._map("deflection", x, y)
        return ax.sum(axis=0), ay.sum(axis=0)

    def potential(self, x, y):
        return self._map("potential", x, y).sum(axis=0)

    def convergence(self, x, y):
        return self._map("convergence", x, y).sum(axis=0)


def stack(profiles: list[LensProfile] | tuple[LensProfile, ...]) -> StackedLens:
    """Stack profiles of the same type (and same static fields) into one :class:`StackedLens`."""
    profiles = tuple(profiles)
    if not profiles:
        raise ValueError("stack() needs at least one profile")
    kinds = {type(p) for p in profiles}
    if len(kinds) != 1:
        names = sorted(k.__name__ for k in kinds)
        raise ValueError(f"stack() needs profiles of one type, got {names}")
    try:
        stacked = jax.tree.map(lambda *leaves: jnp.stack(leaves), *profiles)
    except ValueError as err:
        raise ValueError(f"stack() needs identical static fields: {err}") from err
    return StackedLens(stacked)
