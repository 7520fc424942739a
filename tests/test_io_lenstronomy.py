"""lenstronomy keyword lists <-> jaxcab models (jaxcab.io.lenstronomy).

Round trips are compared to 1e-15 absolute (parameters of order 1: one or two ulps from
t = gamma - 1 + 1, a_m / r_E * r_E, direction +- pi/2, e <-> (q, phi)). Converted models are
compared with lenstronomy 1.14.2's LensModel / LightModel on random parameters: 1e-9 of the
deflection scale where lenstronomy is analytic (EPL, SIS, shear, sheet, NFW, multipoles,
SIS-MST arcs, Sersic, shapelets), 1e-8 for the SIE and the tan-diff arc (lenstronomy's SIE is an
NIE with a 1e-10" core). Points are kept away from profile centres (lenstronomy's 1e-4"
smoothing of the Sersic, its centre floors).
"""

from __future__ import annotations

import jax
import lenstronomy.Util.param_util as param_util
import numpy as np
import pytest
from lenstronomy.LensModel.lens_model import LensModel
from lenstronomy.LightModel.light_model import LightModel

import jaxcab  # noqa: F401  (float64)
from jaxcab.io import lenstronomy as io
from jaxcab.light.sersic import Sersic
from jaxcab.light.shapelets import Shapelets
from jaxcab.mass.base import CompositeLens, LensProfile, stack
from jaxcab.mass.curved_arc import CurvedArcSIE, CurvedArcSIS
from jaxcab.mass.epl import EPL
from jaxcab.mass.multipoles import EllipticalMultipole
from jaxcab.mass.nfw import NFW
from jaxcab.mass.shear import Shear
from jaxcab.mass.sheet import ConvergenceSheet
from jaxcab.mass.sie import SIE
from jaxcab.mass.sis import SIS

ATOL_ROUND_TRIP = 1e-15


def _e(rng):
    phi, q = rng.uniform(-np.pi / 2, np.pi / 2), rng.uniform(0.3, 0.95)
    return param_util.phi_q2_ellipticity(phi, q)


def _centre(rng):
    return dict(center_x=rng.normal(0, 0.1), center_y=rng.normal(0, 0.1))


def _lenstronomy_lens(rng, name):
    """A random lenstronomy keyword dict of profile ``name``."""
    c = _centre(rng)
    if name == "EPL":
        e1, e2 = _e(rng)
        return dict(theta_E=rng.uniform(0.8, 1.5), gamma=rng.uniform(1.6, 2.4), e1=e1, e2=e2, **c)
    if name == "SIE":
        e1, e2 = _e(rng)
        return dict(theta_E=rng.uniform(0.8, 1.5), e1=e1, e2=e2, **c)
    if name == "SIS":
        return dict(theta_E=rng.uniform(0.8, 1.5), **c)
    if name == "NIE":  # the round NIE only: a cored SIS
        return dict(theta_E=rng.uniform(0.8, 1.5), e1=0.0, e2=0.0, s_scale=rng.uniform(0.01, 0.2),
                    **c)
    if name == "SHEAR":
        return dict(gamma1=rng.normal(0, 0.05), gamma2=rng.normal(0, 0.05), ra_0=0.0, dec_0=0.0)
    if name == "CONVERGENCE":
        return dict(kappa=rng.uniform(-0.1, 0.1), ra_0=0.0, dec_0=0.0)
    if name == "MULTIPOLE_ELL":
        r_e = rng.uniform(0.8, 1.5)
        return dict(
            m=int(rng.choice([1, 3, 4])),
            a_m=rng.normal(0, 0.05) * r_e,
            phi_m=rng.uniform(-np.pi, np.pi),
            q=rng.uniform(0.3, 0.95),
            r_E=r_e,
            **c,
        )
    if name == "NFW":
        return dict(Rs=rng.uniform(0.5, 3.0), alpha_Rs=rng.uniform(0.05, 0.5), **c)
    arc = dict(
        tangential_stretch=rng.uniform(2.0, 6.0) * rng.choice([-1, 1]),
        radial_stretch=rng.uniform(0.8, 1.5),
        curvature=rng.uniform(0.4, 1.5),
        direction=rng.uniform(-np.pi, np.pi),
        center_x=rng.uniform(-1, 1),
        center_y=rng.uniform(-1, 1),
    )
    if name == "CURVED_ARC_TAN_DIFF":
        arc["dtan_dtan"] = rng.uniform(-0.3, 0.3)
    return arc


LENS_NAMES = [n for n in io.SUPPORTED_LENS_PROFILES if n != "SHIFT"]
# tolerance of the converted deflection vs lenstronomy (see the module docstring)
TOL = {"SIE": 1e-8, "CURVED_ARC_TAN_DIFF": 1e-8, "NIE": 1e-7}  # NIE: q = 1 - 1e-8 inside


def _points(rng, n=40):
    r = rng.uniform(0.3, 2.0, n)
    t = rng.uniform(-np.pi, np.pi, n)
    return r * np.cos(t), r * np.sin(t)


def _assert_kwargs_equal(a, b):
    (names_a, kwargs_a), (names_b, kwargs_b) = a, b
    assert list(names_a) == list(names_b)
    for kwa, kwb in zip(kwargs_a, kwargs_b, strict=True):
        assert set(kwa) == set(kwb), (kwa, kwb)
        for key in kwa:
            np.testing.assert_allclose(
                kwa[key], kwb[key], rtol=0, atol=ATOL_ROUND_TRIP, err_msg=key
            )


def _assert_same_model(p, q):
    assert jax.tree.structure(p) == jax.tree.structure(q)
    for u, v in zip(jax.tree.leaves(p), jax.tree.leaves(q), strict=True):
        np.testing.assert_allclose(u, v, rtol=0, atol=ATOL_ROUND_TRIP)


def test_param_util_matches_lenstronomy(rng):
    phi, q = rng.uniform(-np.pi / 2, np.pi / 2, 20), rng.uniform(0.05, 1.0, 20)
    for p, qq in zip(phi, q, strict=True):
        e = io.phi_q_to_ellipticity(p, qq)
        np.testing.assert_allclose(e, param_util.phi_q2_ellipticity(p, qq), rtol=0, atol=1e-16)
        np.testing.assert_allclose(
            io.ellipticity_to_phi_q(*e), param_util.ellipticity2phi_q(*e), rtol=0, atol=1e-15
        )
    # lenstronomy caps |e| at 0.9999
    np.testing.assert_allclose(
        io.ellipticity_to_phi_q(1.2, 0.0), param_util.ellipticity2phi_q(1.2, 0.0)
    )


@pytest.mark.parametrize("name", LENS_NAMES)
def test_lens_from_lenstronomy_values_and_round_trip(rng, name):
    for _ in range(3):
        kw = _lenstronomy_lens(rng, name)
        lens = io.lens_from_lenstronomy([name], [kw])
        x, y = _points(rng)
        if name.startswith("CURVED_ARC"):
            x, y = x * 0.3 + kw["center_x"], y * 0.3 + kw["center_y"]
        ref = np.array(LensModel([name]).alpha(x, y, [kw]))
        ours = np.array(lens.deflection(x, y))
        scale = max(np.abs(ref).max(), 1e-3)
        assert np.abs(ours - ref).max() / scale < TOL.get(name, 1e-9), name
        names, kwargs = io.lens_to_lenstronomy(lens)
        _assert_kwargs_equal((names, kwargs), ([name], [kw]))
        # every lenstronomy parameter is written
        func = LensModel(names).lens_model.func_list[0]
        assert set(kwargs[0]) == set(func.param_names)


def _jaxcab_lenses(rng):
    c = (rng.normal(0, 0.1), rng.normal(0, 0.1))
    phi = rng.uniform(-np.pi / 2, np.pi / 2)
    return [
        EPL(rng.uniform(0.8, 1.5), rng.uniform(0.6, 1.4), rng.uniform(0.3, 0.95), phi, *c),
        SIE(rng.uniform(0.8, 1.5), rng.uniform(0.3, 0.95), -phi, *c),
        SIS(rng.uniform(0.8, 1.5), *c),
        SIS(rng.uniform(0.8, 1.5), *c, core=0.02),
        Shear(rng.uniform(0.01, 0.1), rng.uniform(-np.pi / 2, np.pi / 2)),
        ConvergenceSheet(rng.uniform(-0.1, 0.1)),
        EllipticalMultipole(4, 0.03, rng.uniform(-np.pi, np.pi), 0.7, 0.0, 1.2, *c),
        EllipticalMultipole(3, -0.02, rng.uniform(-np.pi, np.pi), 0.8, 0.0, 1.1, *c),
        NFW(rng.uniform(0.5, 3.0), rng.uniform(0.05, 0.5), *c),
        CurvedArcSIS(0.9, 0.4, 1.1, 3.0, 0.8, rng.uniform(-np.pi, np.pi), 0.05, -0.02),
        CurvedArcSIE(-0.5, 0.8, 1.2, -4.0, 0.6, rng.uniform(-np.pi, np.pi), 0.7),
    ]


def test_lens_to_lenstronomy_round_trip_and_values(rng):
    lenses = _jaxcab_lenses(rng)
    for p in lenses:
        names, kwargs = io.lens_to_lenstronomy(p)
        _assert_same_model(io.lens_from_lenstronomy(names, kwargs), p)
    # the composite, in one list, against lenstronomy
    total = CompositeLens(tuple(lenses))
    names, kwargs = io.lens_to_lenstronomy(total)
    assert names.count("SHIFT") == 1  # only the arc with alpha0 != 0
    x, y = _points(rng)
    ref = np.array(LensModel(names).alpha(x, y, kwargs))
    np.testing.assert_allclose(np.array(total.deflection(x, y)), ref, rtol=0, atol=1e-8)
    _assert_same_model(io.lens_from_lenstronomy(names, kwargs), total)


def test_curved_arc_negative_curvature_is_the_flipped_model(rng):
    p = CurvedArcSIE(0.2, -0.3, 1.3, 3.5, -0.7, 0.4, 0.9, 0.01, 0.02)
    back = io.lens_from_lenstronomy(*io.lens_to_lenstronomy(p))
    np.testing.assert_allclose(
        [back.phi_tan, back.s_tan, back.dtan_lambda_tan], [0.4 + np.pi, 0.7, -0.9], atol=1e-15
    )
    x, y = 0.2 + rng.uniform(-0.5, 0.5, 30), -0.3 + rng.uniform(-0.5, 0.5, 30)
    np.testing.assert_allclose(back.deflection(x, y), p.deflection(x, y), atol=1e-13)


def test_stacked_lens_exports_one_entry_each():
    a, b = SIS(1.0, 0.1, 0.0), SIS(0.5, -0.2, 0.3)
    names, kwargs = io.lens_to_lenstronomy(stack([a, b]))
    assert names == ["SIS", "SIS"]
    assert kwargs[1] == dict(theta_E=0.5, center_x=-0.2, center_y=0.3)


def test_multipole_orientation(rng):
    x, y = _points(rng)
    rotated = EllipticalMultipole(4, 0.04, 0.3, 0.7, 0.5, 1.2, 0.05, -0.05)
    with pytest.raises(ValueError, match="approximate_multipoles"):
        io.lens_to_lenstronomy(rotated)
    names, kwargs = io.lens_to_lenstronomy(rotated, approximate_multipoles=True)
    assert kwargs[0]["phi_m"] == pytest.approx(0.8) and kwargs[0]["q"] == 0.7
    # q = 1: no ellipse orientation, the mapping phi_m + phi is exact
    circ = EllipticalMultipole(3, 0.04, 0.3, 1.0, 0.5, 1.2, 0.05, -0.05)
    names, kwargs = io.lens_to_lenstronomy(circ)
    ref = np.array(LensModel(names).alpha(x, y, kwargs))
    np.testing.assert_allclose(np.array(circ.deflection(x, y)), ref, rtol=0, atol=1e-12)


def test_shift_handling():
    arc = dict(
        tangential_stretch=3.0,
        radial_stretch=1.1,
        curvature=0.8,
        direction=0.3,
        center_x=0.5,
        center_y=0.2,
    )
    lens = io.lens_from_lenstronomy(
        ["CURVED_ARC_SIS_MST", "SHIFT"], [arc, dict(alpha_x=0.1, alpha_y=-0.2)]
    )
    assert isinstance(lens, CurvedArcSIS)
    assert (float(lens.alpha0_x), float(lens.alpha0_y)) == (0.1, -0.2)
    with pytest.raises(ValueError, match="SHIFT"):
        io.lens_from_lenstronomy(["SIS", "SHIFT"], [dict(theta_E=1.0), dict(alpha_x=0, alpha_y=0)])


@pytest.mark.parametrize(
    "names, kwargs, match",
    [
        (["SPEMD"], [{}], "supported: \\['EPL'"),
        (["SHEAR"], [dict(gamma1=0.1, gamma2=0.0, ra_0=0.1, dec_0=0.0)], "ra_0"),
        (["CONVERGENCE"], [dict(kappa=0.1, ra_0=0.0, dec_0=0.2)], "dec_0"),
        (["SIS"], [dict(theta_E=1.0, e1=0.1)], "unknown keyword"),
        (["SIS"], [dict(center_x=0.0)], "missing 'theta_E'"),
        (["SIS", "SIS"], [dict(theta_E=1.0)], "entries"),
        (["EPL"], [dict(theta_E=1.0, gamma=3.5, e1=0.0, e2=0.0)], "EPL.t"),
        (["NIE"], [dict(theta_E=1.0, e1=0.1, e2=0.0, s_scale=0.01)], "round NIE"),
        (["NIE"], [dict(theta_E=1.0, e1=0.0, e2=0.0, s_scale=-0.01)], "SIS.core"),
        (
            ["CURVED_ARC_TAN_DIFF"],
            [
                dict(
                    tangential_stretch=1.5,
                    radial_stretch=3.0,
                    curvature=0.7,
                    dtan_dtan=0.2,
                    direction=0.0,
                    center_x=0.0,
                    center_y=0.0,
                )
            ],
            "no exact",
        ),
    ],
)
def test_bad_lens_input(names, kwargs, match):
    with pytest.raises(ValueError, match=match):
        io.lens_from_lenstronomy(names, kwargs)


def test_bad_lens_export():
    with pytest.raises(ValueError, match="cannot export"):
        io.lens_to_lenstronomy(_NotALens())
    with pytest.raises(ValueError, match="scalar"):
        io.lens_to_lenstronomy(SIS(np.array([1.0, 2.0])))


class _NotALens(LensProfile):  # a lens jaxcab cannot export
    def deflection(self, x, y):
        return x, y


# ---------------------------------------------------------------------------------- light
def _lenstronomy_light(rng):
    e1, e2 = _e(rng)
    sersic = dict(
        amp=rng.uniform(1, 20),
        R_sersic=rng.uniform(0.1, 0.6),
        n_sersic=rng.uniform(0.7, 5.0),
        e1=e1,
        e2=e2,
        **_centre(rng),
    )
    n_max = 4
    shapelets = dict(
        amp=list(rng.normal(0, 1, (n_max + 1) * (n_max + 2) // 2)),
        n_max=n_max,
        beta=rng.uniform(0.05, 0.2),
        **_centre(rng),
    )
    return ["SERSIC_ELLIPSE", "SHAPELETS"], [sersic, shapelets]


def test_light_values_and_round_trips(rng):
    names, kwargs = _lenstronomy_light(rng)
    light = io.light_from_lenstronomy(names, kwargs)
    assert light[0].b_n == "approx"
    x, y = _points(rng)
    x, y = 0.3 * x, 0.3 * y
    ref = LightModel(names).surface_brightness(x, y, kwargs)
    np.testing.assert_allclose(light.surface_brightness(x, y), ref, rtol=1e-9, atol=0)
    _assert_kwargs_equal(io.light_to_lenstronomy(light), (names, kwargs))
    # jaxcab -> lenstronomy -> jaxcab
    _assert_same_model(io.light_from_lenstronomy(*io.light_to_lenstronomy(light)), light)
    funcs = LightModel(names).func_list
    for f, kw in zip(funcs, io.light_to_lenstronomy(light)[1], strict=True):
        assert set(kw) == set(f.param_names)


def test_bad_light_input():
    with pytest.raises(ValueError, match="b_n='exact'"):
        io.light_to_lenstronomy(Sersic(1.0, 0.3, 2.0, 0.8, 0.1))
    with pytest.raises(ValueError, match="soft core"):
        io.light_to_lenstronomy(Sersic(1.0, 0.3, 2.0, 0.8, 0.1, b_n="approx", core=0.01))
    with pytest.raises(ValueError, match="coefficients is None"):
        io.light_to_lenstronomy(Shapelets(2, 0.1))
    with pytest.raises(ValueError,
                       match="supported: \\['SERSIC_ELLIPSE', 'SHAPELETS', 'UNIFORM'\\]"):
        io.light_from_lenstronomy(["HERNQUIST"], [{}])
    with pytest.raises(ValueError, match="Shapelets.coefficients must have shape"):
        io.light_from_lenstronomy(["SHAPELETS"], [dict(amp=[1.0, 2.0], n_max=2, beta=0.1)])
