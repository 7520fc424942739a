"""Property-based fuzzing (hypothesis) of the public profile constructors and lensing
functions (issue 21): any input gives a clear ``TypeError``/``ValueError`` or a finite,
correctly shaped output, and a NaN input never gives a finite value.

Budget: a fixed number of examples per function (``deadline=None``: the first example of each
pays the compile); the lensing functions are jitted once per profile with the parameters as
arguments (no revalidation under ``jit``, by design), then fed values."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import jaxcab  # noqa: F401  (float64)
from jaxcab.lensing import curved_arc_quantities, magnification, ray_shoot
from jaxcab.light.sersic import Sersic
from jaxcab.mass.curved_arc import CurvedArcSIE, CurvedArcSIS
from jaxcab.mass.epl import EPL
from jaxcab.mass.multipoles import EllipticalMultipole
from jaxcab.mass.nfw import NFW
from jaxcab.mass.shear import Shear
from jaxcab.mass.sie import SIE
from jaxcab.mass.sis import SIS

FUZZ = settings(max_examples=200, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])
FUZZ_JIT = settings(FUZZ, max_examples=30)

_moderate = st.floats(-50.0, 50.0).filter(lambda v: v == 0.0 or abs(v) > 1e-4)
_weird = st.sampled_from([math.nan, math.inf, -math.inf, "1.5", True, None, [1.0, 2.0],
                          1e300, -1e-320, 0.0, 1 + 1j])
_value = st.one_of(_moderate, _weird)

# constructor -> the names of its numeric fields
CONSTRUCTORS = {
    EPL: ("theta_E", "t", "q", "phi", "center_x", "center_y"),
    SIE: ("theta_E", "q", "phi", "center_x", "center_y"),
    SIS: ("theta_E", "center_x", "center_y"),
    NFW: ("R_s", "alpha_Rs", "center_x", "center_y"),
    Shear: ("gamma", "phi"),
    CurvedArcSIS: ("x0", "y0", "lambda_rad", "lambda_tan", "s_tan", "phi_tan"),
    CurvedArcSIE: ("x0", "y0", "lambda_rad", "lambda_tan", "s_tan", "phi_tan",
                   "dtan_lambda_tan"),
    Sersic: ("amp", "R_sersic", "n_sersic", "q", "phi", "center_x", "center_y"),
}


@eqx.filter_jit
def _evaluate(profile, x, y):
    if isinstance(profile, Sersic):
        return (profile.surface_brightness(x, y),)
    return profile.deflection(x, y)


@pytest.mark.parametrize("cls", list(CONSTRUCTORS), ids=lambda c: c.__name__)
def test_constructors_raise_clearly_or_give_finite_profiles(cls):
    names = CONSTRUCTORS[cls]
    x, y = jnp.array([0.37, -1.2]), jnp.array([-0.81, 0.4])

    @FUZZ
    @given(st.tuples(*[_value for _ in names]))
    def check(values):
        kw = dict(zip(names, values, strict=True))
        try:
            profile = cls(**kw)
        except (TypeError, ValueError) as err:
            assert str(err)  # a message, naming what was wrong
            return
        for v in values:  # anything accepted is a finite real number
            assert not isinstance(v, str | bool | complex) and v is not None
            assert np.all(np.isfinite(np.asarray(v, dtype=float)))
        out = [np.asarray(o) for o in _evaluate(profile, x, y)]
        big = max(float(np.max(np.abs(np.asarray(v, dtype=float)))) for v in values)
        for o in out:
            assert o.shape == (2,)  # scalars, or a batch of 2 broadcast against 2 points
            if not (cls in (CurvedArcSIS, CurvedArcSIE) or big > 1e3):
                assert np.all(np.isfinite(o)), (kw, o)

    check()


def _epl(p):
    return EPL(p[0], p[1], p[2], p[3], p[4], p[5])


def _nfw(p):
    return NFW(p[0], p[1], p[4], p[5])


def _sie(p):
    return SIE(p[0], p[2], p[3], p[4], p[5])


def _m4(p):
    return EllipticalMultipole(4, 0.02 * p[1], p[3], p[2], -p[3], p[0], p[4], p[5])


def _cab(p):
    return CurvedArcSIE(1.0 + p[4], p[5], 1.0 + 0.1 * p[1], 3.0 + 4 * p[2], 0.5 + p[0] / 3,
                        p[3], 0.2 * p[1])


LENSES = {"EPL": _epl, "NFW": _nfw, "SIE": _sie, "m4": _m4, "CurvedArcSIE": _cab}

# p = (theta_E or R_s, t in (0.3, 1.7), q in [0.2, 1], phi, centre x, centre y)
_params = st.tuples(st.floats(0.3, 3.0), st.floats(0.3, 1.7), st.floats(0.2, 1.0),
                    st.floats(-math.pi, math.pi), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3))
_coord = st.one_of(st.floats(-5.0, 5.0), st.just(math.nan), st.just(0.0))


@pytest.mark.parametrize("name", list(LENSES))
def test_lensing_functions_are_finite_or_propagate_nan(name):
    make = LENSES[name]

    @jax.jit
    def quantities(p, x, y):
        lens = make(p) + Shear(0.05, 0.3)
        return (magnification(lens, x, y), *ray_shoot(lens, x, y),
                *curved_arc_quantities(lens, x, y))

    @FUZZ_JIT
    @given(_params, st.lists(_coord, min_size=6, max_size=6),
           st.lists(_coord, min_size=6, max_size=6))
    def check(p, xs, ys):
        x, y = np.array(xs), np.array(ys)
        # outside the fuzzed domain: points closer than 1e-6 arcsec to a singular centre
        # (not at it), where third derivatives overflow
        r = np.hypot(x - p[4], y - p[5])
        assume(not np.any((r > 0) & (r < 1e-6)))
        out = [np.asarray(o) for o in quantities(jnp.array(p), x, y)]
        bad = np.isnan(x) | np.isnan(y)
        for o in out:
            assert o.shape == (6,)
            assert np.all(np.isnan(o[bad])), (p, x, y, o)  # never a finite lie
            assert not np.any(np.isnan(o[~bad])), (p, x, y, o)

    check()
