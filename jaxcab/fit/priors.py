"""Gaussian priors of a fit set-up on named physical quantities (a published model's priors).

A :class:`GaussianPrior` on ``quantity`` (one of :data:`QUANTITIES`) adds
``0.5 ((v - mean) / sigma)²`` to the loss (``-log p``, up to a constant), and, where
``lower`` / ``upper`` are finite, a wall ``0.5 ((lower - v) / BOUND_WIDTH)²`` below ``lower``
(and above ``upper``): a Gaussian truncated to ``[lower, upper]``, smooth enough for the
gradient solvers (the wall's gradient is continuous at the bound). The set-up carries its
priors (``MacroModel(priors=...)``); they enter the optimiser's loss, its least-squares
residuals and the NUTS log density alike.

Quantities (constrained values): ``gamma`` (the EPL slope in lenstronomy's convention,
``t + 1``), ``theta_E`` (arcsec), ``q`` (the EPL axis ratio), ``gamma_ext``, ``a1``, ``a3``,
``a4`` (multipole amplitudes ``a_m``, normalised at theta_E), ``satellite_theta_E``
(arcsec), ``satellite_x``, ``satellite_y`` (arcsec).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence

import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxcab.fit.transforms import Params, q_phi_from_ellipticity

#: width of the wall outside a truncated prior's bounds (units of the quantity)
BOUND_WIDTH = 1e-3


def _amplitude(c):
    return jnp.sqrt(c[0] ** 2 + c[1] ** 2 + 1e-30)  # finite gradient at a = 0


#: quantity -> (the parameter entry it reads, its value from that entry)
QUANTITIES: dict[str, tuple[str, Callable]] = {
    "gamma": ("t", lambda v: v + 1.0),
    "theta_E": ("theta_E", lambda v: v),
    "q": ("e_lens", lambda v: q_phi_from_ellipticity(v)[0]),
    "gamma_ext": ("gamma_ext", _amplitude),
    "a1": ("multipole_1", _amplitude),
    "a3": ("multipole_3", _amplitude),
    "a4": ("multipole_4", _amplitude),
    "satellite_theta_E": ("satellite_theta_E", lambda v: v),
    "satellite_x": ("satellite_center", lambda v: v[0]),
    "satellite_y": ("satellite_center", lambda v: v[1]),
}


def _number(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"GaussianPrior.{name} must be a number, got {type(value).__name__}")
    return float(value)


@dataclasses.dataclass(frozen=True)
class GaussianPrior:
    """A Gaussian prior ``N(mean, sigma²)`` on ``quantity`` (:data:`QUANTITIES`), truncated
    to ``[lower, upper]`` (default unbounded). Hashable: a set-up holds it as a static
    field."""

    quantity: str
    mean: float
    sigma: float
    lower: float = -math.inf
    upper: float = math.inf

    def __post_init__(self):
        if not isinstance(self.quantity, str):
            raise TypeError(f"GaussianPrior.quantity must be a str, got "
                            f"{type(self.quantity).__name__}")
        if self.quantity not in QUANTITIES:
            raise ValueError(f"GaussianPrior.quantity must be one of {sorted(QUANTITIES)}, got "
                             f"{self.quantity!r}")
        for name in ("mean", "sigma", "lower", "upper"):
            object.__setattr__(self, name, _number(name, getattr(self, name)))
        if not (math.isfinite(self.mean) and math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"GaussianPrior({self.quantity!r}): mean must be finite and sigma "
                             f"finite and > 0, got mean={self.mean}, sigma={self.sigma}")
        if not self.lower < self.upper or math.isnan(self.lower) or math.isnan(self.upper):
            raise ValueError(f"GaussianPrior({self.quantity!r}): need lower < upper, got "
                             f"[{self.lower}, {self.upper}]")

    @property
    def entry(self) -> str:
        """The parameter entry the prior reads."""
        return QUANTITIES[self.quantity][0]

    def value(self, params: Params) -> Float[Array, ""]:
        """The quantity's value at ``params``."""
        entry, fn = QUANTITIES[self.quantity]
        return fn(params[entry])

    def residuals(self, params: Params) -> Float[Array, " 2"]:
        """``(v - mean) / sigma`` and the bound wall's residual (0 inside the bounds)."""
        v = self.value(params)
        wall = jnp.zeros_like(v)
        if math.isfinite(self.lower):
            wall = wall + jnp.maximum(self.lower - v, 0.0)
        if math.isfinite(self.upper):
            wall = wall + jnp.maximum(v - self.upper, 0.0)
        return jnp.stack([(v - self.mean) / self.sigma, wall / BOUND_WIDTH])


def as_priors(priors) -> tuple[GaussianPrior, ...]:
    """A tuple of :class:`GaussianPrior` from a sequence of them (or of their argument
    tuples / dicts); ``TypeError`` for anything else."""
    if priors is None:
        return ()
    if isinstance(priors, GaussianPrior) or not isinstance(priors, Sequence) or isinstance(
            priors, str):
        raise TypeError(f"priors must be a sequence of GaussianPrior, got "
                        f"{type(priors).__name__}")
    out = []
    for p in priors:
        if isinstance(p, GaussianPrior):
            out.append(p)
        elif isinstance(p, Mapping):
            out.append(GaussianPrior(**p))
        elif isinstance(p, tuple):
            out.append(GaussianPrior(*p))
        else:
            raise TypeError(f"each prior must be a GaussianPrior, a dict or a tuple of its "
                            f"fields, got {type(p).__name__}")
    return tuple(out)


def prior_residuals(priors: tuple[GaussianPrior, ...], params: Params) -> Float[Array, " k"]:
    """The residuals of all ``priors`` (2 each): the loss term is half their sum of
    squares."""
    if not priors:
        return jnp.zeros((0,))
    return jnp.concatenate([p.residuals(params) for p in priors])
