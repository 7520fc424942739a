"""Random lens parameters of the paper's mocks (Table tab:mock_params, Appendix C).

Every distribution and constant lives in the three prior tables below; a draw takes a numpy
``Generator`` (or a seed) and keyword overrides, either a distribution or a plain number
(a fixed value):

    >>> params = sample_lens_params(0, case="multipoles", theta_E=1.5)
    >>> lens = params.lens()                     # EPL + Shear + 3 EllipticalMultipole
    >>> params == MockLensParams.from_dict(params.to_dict())   # JSON round trip
    True

Conventions (as in the rest of jaxcab): arcsec, radians counter-clockwise from +x. The EPL
slope ``t`` is the paper's (kappa ∝ R^-t). The multipoles share the EPL's ``q``, ``phi``
(their reference ellipse), ``theta_E`` and centre, and their ``phi_m`` is measured from the
ellipse's major axis (jaxcab's :class:`~jaxcab.mass.multipoles.EllipticalMultipole`), which is
the paper's Eq. ell_multipole: ``phi_4 = 0`` is an m = 4 aligned with the ellipse.

Each parameter is drawn by inverting its CDF at one uniform variate, one variate per entry of
the prior table in key order (a :class:`Fixed` entry consumes and ignores its variate), so a
seed fixes every parameter and overriding one parameter, by a number or by another
distribution, leaves the draws of all the others unchanged (see :func:`sample_from`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np
from scipy.special import ndtri

from jaxcab.mass.base import CompositeLens
from jaxcab.mass.epl import EPL
from jaxcab.mass.multipoles import EllipticalMultipole
from jaxcab.mass.shear import Shear

# ------------------------------------------------------------------------------------------
# distributions


@dataclasses.dataclass(frozen=True)
class Fixed:
    """A constant."""

    value: float

    def from_uniform(self, u: float) -> float:
        return float(self.value)


@dataclasses.dataclass(frozen=True)
class Uniform:
    """Uniform on [low, high] (the paper's U(a, b))."""

    low: float
    high: float

    def __post_init__(self):
        if not (np.isfinite(self.low) and np.isfinite(self.high) and self.high >= self.low):
            raise ValueError(f"Uniform needs finite low <= high, got {self.low}, {self.high}")

    def from_uniform(self, u: float) -> float:
        return float(self.low + (self.high - self.low) * u)


@dataclasses.dataclass(frozen=True)
class Normal:
    """Normal with mean ``mean`` and standard deviation ``std`` (the paper's N(mu, sigma))."""

    mean: float
    std: float

    def __post_init__(self):
        if not (np.isfinite(self.mean) and np.isfinite(self.std) and self.std >= 0):
            raise ValueError(f"Normal needs finite mean, std >= 0, got {self.mean}, {self.std}")

    def from_uniform(self, u: float) -> float:
        return float(self.mean + self.std * ndtri(u))


@dataclasses.dataclass(frozen=True)
class RandomSign:
    """+value or -value with probability 1/2 each (the paper's a_4 = ±0.015)."""

    value: float

    def from_uniform(self, u: float) -> float:
        return float(self.value if u < 0.5 else -self.value)


Distribution = Fixed | Uniform | Normal | RandomSign

PI = math.pi

#: EPL + external shear, Table tab:mock_params (theta_E = 3", configurable).
EPL_SHEAR_PRIORS: Mapping[str, Distribution] = MappingProxyType(
    {
        "theta_E": Fixed(3.0),
        "t": Normal(1.0, 0.1),
        "q": Uniform(0.5, 0.95),
        "phi": Uniform(-PI, PI),
        "gamma_ext": Uniform(0.0, 0.15),
        "phi_ext": Uniform(-PI, PI),
        "center_x": Fixed(0.0),
        "center_y": Fixed(0.0),
    }
)

#: Elliptical multipoles of case (ii), Table tab:mock_params: a_4 = ±1.5%, phi_4 = 0.
MULTIPOLE_PRIORS: Mapping[str, Distribution] = MappingProxyType(
    {
        "a1": Normal(0.0, 0.005),
        "phi1": Uniform(-PI / 2, PI / 2),
        "a3": Normal(0.0, 0.005),
        "phi3": Uniform(-PI / 6, PI / 6),
        "a4": RandomSign(0.015),
        "phi4": Fixed(0.0),
    }
)

#: The "physical" m = 4 of Appendix C (Table tab:sys_uncert): a_4 ~ N(0, 0.01),
#: phi_4 ~ U(-pi/8, pi/8); m = 1, 3 as in :data:`MULTIPOLE_PRIORS`.
MULTIPOLE_PRIORS_PHYSICAL: Mapping[str, Distribution] = MappingProxyType(
    {**MULTIPOLE_PRIORS, "a4": Normal(0.0, 0.01), "phi4": Uniform(-PI / 8, PI / 8)}
)

CASES = ("baseline", "multipoles", "multipoles_physical", "subhalo")
"""Lens cases: ``subhalo`` draws the baseline EPL + shear (the halo is added separately,
:mod:`jaxcab.mocks.subhalo`)."""


def as_rng(seed: np.random.Generator | int | None) -> np.random.Generator:
    """A numpy ``Generator``: ``seed`` itself if it is one, else ``default_rng(seed)``."""
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is not None and not isinstance(seed, int | np.integer):
        raise ValueError(f"seed must be a numpy Generator, an int or None, got {seed!r}")
    return np.random.default_rng(seed)


def _as_distribution(name: str, value) -> Distribution:
    if isinstance(value, Fixed | Uniform | Normal | RandomSign):
        return value
    if isinstance(value, int | float | np.integer | np.floating) and np.isfinite(value):
        return Fixed(float(value))
    raise ValueError(
        f"override {name!r} must be a distribution (Fixed, Uniform, Normal, RandomSign) or a "
        f"finite number, got {value!r}"
    )


def merge_priors(
    priors: Mapping[str, Distribution], overrides: Mapping[str, Any]
) -> dict[str, Distribution]:
    """``priors`` with some entries replaced; unknown names raise ``ValueError``."""
    unknown = sorted(set(overrides) - set(priors))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown}; allowed: {sorted(priors)}")
    return {k: _as_distribution(k, overrides.get(k, v)) for k, v in priors.items()}


def sample_from(priors: Mapping[str, Distribution], rng: np.random.Generator) -> dict[str, float]:
    """One draw of every entry: ``len(priors)`` uniform variates, mapped in key order by each
    distribution's inverse CDF (``from_uniform``)."""
    u = rng.random(len(priors))
    u = np.clip(u, np.finfo(float).tiny, None)  # rng.random() can return exactly 0
    return {k: d.from_uniform(float(ui)) for (k, d), ui in zip(priors.items(), u, strict=True)}


# ------------------------------------------------------------------------------------------
# parameter records


@dataclasses.dataclass(frozen=True)
class EPLShearParams:
    """EPL (``theta_E`` arcsec, slope ``t``, axis ratio ``q``, position angle ``phi`` rad,
    centre arcsec) plus external shear (``gamma_ext``, ``phi_ext`` rad)."""

    theta_E: float
    t: float
    q: float
    phi: float
    gamma_ext: float
    phi_ext: float
    center_x: float = 0.0
    center_y: float = 0.0

    def epl(self) -> EPL:
        return EPL(self.theta_E, self.t, self.q, self.phi, self.center_x, self.center_y)

    def shear(self) -> Shear:
        return Shear(self.gamma_ext, self.phi_ext)

    def lens(self) -> CompositeLens:
        """``EPL + Shear``."""
        return self.epl() + self.shear()


@dataclasses.dataclass(frozen=True)
class MultipoleParams:
    """Amplitudes ``a1, a3, a4`` and angles ``phi1, phi3, phi4`` (rad, from the reference
    ellipse's major axis) of the m = 1, 3, 4 elliptical multipoles."""

    a1: float
    phi1: float
    a3: float
    phi3: float
    a4: float
    phi4: float

    def components(self, macro: EPLShearParams) -> tuple[EllipticalMultipole, ...]:
        """The three multipoles on the reference ellipse (q, phi, theta_E, centre) of ``macro``."""
        common = dict(
            q=macro.q,
            phi=macro.phi,
            theta_E=macro.theta_E,
            center_x=macro.center_x,
            center_y=macro.center_y,
        )
        orders = ((1, self.a1, self.phi1), (3, self.a3, self.phi3), (4, self.a4, self.phi4))
        return tuple(EllipticalMultipole(m, a, p, **common) for m, a, p in orders)


@dataclasses.dataclass(frozen=True)
class MockLensParams:
    """The smooth lens of a mock: EPL + shear, and optionally elliptical multipoles."""

    macro: EPLShearParams
    multipoles: MultipoleParams | None = None

    def lens(self) -> CompositeLens:
        """``EPL + Shear [+ m=1 + m=3 + m=4]`` (a :class:`~jaxcab.mass.base.CompositeLens`)."""
        lens = self.macro.lens()
        if self.multipoles is not None:
            for comp in self.multipoles.components(self.macro):
                lens = lens + comp
        return lens

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (floats and None)."""
        return {
            "macro": {k: float(v) for k, v in dataclasses.asdict(self.macro).items()},
            "multipoles": None
            if self.multipoles is None
            else {k: float(v) for k, v in dataclasses.asdict(self.multipoles).items()},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> MockLensParams:
        try:
            macro = EPLShearParams(**d["macro"])
            mp = d.get("multipoles")
            multipoles = None if mp is None else MultipoleParams(**mp)
        except (KeyError, TypeError) as err:
            raise ValueError(f"not a MockLensParams dict: {err}") from err
        return cls(macro, multipoles)


# ------------------------------------------------------------------------------------------
# draws


def sample_epl_shear(seed: np.random.Generator | int | None = None, **overrides) -> EPLShearParams:
    """EPL + shear parameters from :data:`EPL_SHEAR_PRIORS` (overrides by keyword, e.g.
    ``theta_E=1.5`` or ``t=Normal(1.0, 0.05)``)."""
    rng = as_rng(seed)
    return EPLShearParams(**sample_from(merge_priors(EPL_SHEAR_PRIORS, overrides), rng))


def sample_multipoles(
    seed: np.random.Generator | int | None = None, *, physical: bool = False, **overrides
) -> MultipoleParams:
    """Multipole parameters from :data:`MULTIPOLE_PRIORS` (or, ``physical=True``,
    :data:`MULTIPOLE_PRIORS_PHYSICAL`), with keyword overrides."""
    rng = as_rng(seed)
    base = MULTIPOLE_PRIORS_PHYSICAL if physical else MULTIPOLE_PRIORS
    return MultipoleParams(**sample_from(merge_priors(base, overrides), rng))


def sample_lens_params(
    seed: np.random.Generator | int | None = None, case: str = "baseline", **overrides
) -> MockLensParams:
    """The smooth lens of one mock of ``case`` (see :data:`CASES`).

    EPL + shear first, then (``multipoles``, ``multipoles_physical``) the multipoles, from the
    same generator. Overrides may name any EPL/shear or multipole parameter.
    """
    if case not in CASES:
        raise ValueError(f"case must be one of {CASES}, got {case!r}")
    rng = as_rng(seed)
    macro_kw = {k: v for k, v in overrides.items() if k in EPL_SHEAR_PRIORS}
    multi_kw = {k: v for k, v in overrides.items() if k not in EPL_SHEAR_PRIORS}
    with_multipoles = case in ("multipoles", "multipoles_physical")
    if multi_kw and not with_multipoles:
        merge_priors(EPL_SHEAR_PRIORS, multi_kw)  # raises: names unknown to this case
    macro = sample_epl_shear(rng, **macro_kw)
    multipoles = (
        sample_multipoles(rng, physical=case == "multipoles_physical", **multi_kw)
        if with_multipoles
        else None
    )
    return MockLensParams(macro, multipoles)
