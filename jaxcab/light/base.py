"""The light-profile protocol, linear amplitudes and composition.

A light profile is an ``equinox.Module`` whose fields are its parameters. It provides
``surface_brightness(x, y)``: flux per unit solid angle (flux / arcsec², the convention of
lenstronomy's ``LightModel.surface_brightness``) at points ``(x, y)`` in arcsec; arrays of any
shape, broadcast against each other.

Every profile is linear in some of its parameters (its *amplitudes*). ``basis(x, y)`` returns the
images per unit amplitude, shape ``(n_linear, *shape)``, so that

    surface_brightness(x, y) == tensordot(amplitudes, basis(x, y), axes=1)

and a linear solve can build its design matrix without knowing the profile types;
``with_amplitudes(coeffs)`` returns a copy with the solved amplitudes put back. ``n_linear`` is a
static Python int (it fixes shapes).

Profiles compose by ``+`` into a :class:`CompositeLight`, whose amplitudes are the concatenation
of its components' amplitudes, in order.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float


def _broadcast(x: ArrayLike, y: ArrayLike) -> tuple[Array, Array]:
    x = jnp.asarray(x, dtype=jnp.float64)
    y = jnp.asarray(y, dtype=jnp.float64)
    return jnp.broadcast_arrays(x, y)


def _check_amplitudes(owner: str, n_linear: int, coeffs) -> Array:
    coeffs = jnp.asarray(coeffs, dtype=jnp.float64)
    if coeffs.shape != (n_linear,):
        raise ValueError(
            f"{owner}.with_amplitudes needs {n_linear} amplitudes (shape ({n_linear},)), "
            f"got shape {coeffs.shape}"
        )
    return coeffs


class LightProfile(eqx.Module):
    """Abstract light profile. Subclasses are final modules; their fields are the parameters."""

    @abc.abstractmethod
    def surface_brightness(
        self, x: Float[ArrayLike, "*shape"], y: Float[ArrayLike, "*shape"]
    ) -> Float[Array, "*shape"]:
        """Surface brightness (flux / arcsec²) at points (x, y) in arcsec."""

    @property
    @abc.abstractmethod
    def n_linear(self) -> int:
        """Number of linear amplitudes (a static Python int)."""

    @abc.abstractmethod
    def basis(
        self, x: Float[ArrayLike, "*shape"], y: Float[ArrayLike, "*shape"]
    ) -> Float[Array, " n_linear *shape"]:
        """Surface brightness per unit amplitude, one image per linear amplitude."""

    @property
    @abc.abstractmethod
    def amplitudes(self) -> Float[Array, " n_linear"]:
        """The current linear amplitudes, in the order of :meth:`basis`."""

    @abc.abstractmethod
    def with_amplitudes(self, coeffs: Float[ArrayLike, " n_linear"]) -> LightProfile:
        """A copy with the linear amplitudes set to ``coeffs`` (shape ``(n_linear,)``)."""

    def __add__(self, other: LightProfile) -> CompositeLight:
        if not isinstance(other, LightProfile):
            return NotImplemented
        left = self.components if isinstance(self, CompositeLight) else (self,)
        right = other.components if isinstance(other, CompositeLight) else (other,)
        return CompositeLight(left + right)


class SingleAmplitudeLight(LightProfile):
    """A profile ``amp * unit(x, y)`` whose only linear amplitude is its field ``amp``.

    Subclasses define the ``amp`` field and ``_unit(x, y)``, the surface brightness at unit
    amplitude; this class supplies the linear-amplitude interface.
    """

    @abc.abstractmethod
    def _unit(self, x, y):
        """Surface brightness at unit amplitude."""

    def surface_brightness(self, x, y):
        return self.amp * self._unit(x, y)

    @property
    def n_linear(self) -> int:
        return 1

    def basis(self, x, y):
        return self._unit(x, y)[None]

    @property
    def amplitudes(self):
        return jnp.atleast_1d(self.amp)

    def with_amplitudes(self, coeffs):
        coeffs = _check_amplitudes(type(self).__name__, 1, coeffs)
        return eqx.tree_at(lambda s: s.amp, self, coeffs[0])


class CompositeLight(LightProfile):
    """Sum of light profiles; amplitudes and basis images concatenate in component order."""

    components: tuple[LightProfile, ...]

    def __check_init__(self):
        if len(self.components) == 0:
            raise ValueError("CompositeLight needs at least one component")
        for c in self.components:
            if not isinstance(c, LightProfile):
                raise ValueError(f"CompositeLight components must be light profiles, got {type(c)}")

    def surface_brightness(self, x, y):
        x, y = _broadcast(x, y)
        return sum((c.surface_brightness(x, y) for c in self.components), jnp.zeros_like(x))

    @property
    def n_linear(self) -> int:
        return sum(c.n_linear for c in self.components)

    def basis(self, x, y):
        x, y = _broadcast(x, y)
        return jnp.concatenate([c.basis(x, y) for c in self.components], axis=0)

    @property
    def amplitudes(self):
        return jnp.concatenate([jnp.atleast_1d(c.amplitudes) for c in self.components])

    def with_amplitudes(self, coeffs):
        coeffs = _check_amplitudes("CompositeLight", self.n_linear, coeffs)
        out, start = [], 0
        for c in self.components:
            out.append(c.with_amplitudes(coeffs[start : start + c.n_linear]))
            start += c.n_linear
        return CompositeLight(tuple(out))

    def __len__(self) -> int:
        return len(self.components)

    def __getitem__(self, i: int) -> LightProfile:
        return self.components[i]
