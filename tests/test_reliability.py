"""Profiles and lensing functions never turn bad input into a finite answer (issue 21):
NaN coordinates give NaN (also through the CAB quantities), the centre keeps finite values and
gradients, out-of-domain parameters under ``jit`` give NaN, construction checks types, shapes
and the EPL's accurate range."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.lensing import curved_arc_quantities, hessian, magnification
from jaxcab.mass.base import stack
from jaxcab.mass.curved_arc import CurvedArcSIE, CurvedArcSIS
from jaxcab.mass.epl import EPL
from jaxcab.mass.multipoles import EllipticalMultipole
from jaxcab.mass.nfw import NFW
from jaxcab.mass.shear import Shear
from jaxcab.mass.sie import SIE
from jaxcab.mass.sis import SIS

LENSES = {
    "EPL": EPL(theta_E=1.0, t=1.1, q=0.7, phi=0.3, center_x=0.05),
    "NFW": NFW(R_s=2.0, alpha_Rs=0.5, center_y=-0.1),
    "SIE": SIE(theta_E=1.0, q=0.7, phi=0.3),
    "SIS": SIS(theta_E=1.0),
    "m1": EllipticalMultipole(m=1, a_m=0.01, phi_m=0.1, q=0.8, phi=0.2, theta_E=1.0),
    "m3": EllipticalMultipole(m=3, a_m=0.01, phi_m=0.1, q=0.8, phi=0.2, theta_E=1.0),
    "m4": EllipticalMultipole(m=4, a_m=0.01, phi_m=0.1, q=0.8, phi=0.2, theta_E=1.0),
    "CurvedArcSIS": CurvedArcSIS(x0=1.0, y0=0.2, lambda_rad=1.1, lambda_tan=5.0, s_tan=0.9,
                                 phi_tan=1.0),
    "CurvedArcSIE": CurvedArcSIE(x0=1.0, y0=0.2, lambda_rad=1.1, lambda_tan=5.0, s_tan=0.9,
                                 phi_tan=1.0, dtan_lambda_tan=0.3),
}


@pytest.mark.parametrize("name", list(LENSES))
def test_nan_coordinates_give_nan(name):
    lens = LENSES[name] + Shear(gamma=0.05, phi=0.1)
    x = jnp.array([jnp.nan, 0.7, 0.3])
    y = jnp.array([0.4, jnp.nan, 0.5])
    mu = np.asarray(magnification(lens, x, y))
    assert np.all(np.isnan(mu[:2])) and np.isfinite(mu[2])
    ax, ay = (np.asarray(a) for a in LENSES[name].deflection(x, y))
    assert np.all(np.isnan(ax[:2]) & np.isnan(ay[:2]))
    assert np.isfinite(ax[2]) and np.isfinite(ay[2])
    cq = curved_arc_quantities(lens, x, y)
    for field, v in zip(cq._fields, cq, strict=True):
        v = np.asarray(v)
        assert np.all(np.isnan(v[:2])), (field, v)
        assert np.isfinite(v[2]), (field, v)


@pytest.mark.parametrize("name", ["EPL", "NFW", "SIE", "SIS", "m1", "m4"])
def test_centre_values_and_gradients_stay_finite(name):
    lens = LENSES[name]
    cx, cy = float(lens.center_x), float(lens.center_y)
    hess = np.asarray(hessian(lens, jnp.array([cx]), jnp.array([cy])))
    assert np.all(np.isfinite(hess))
    params, static = eqx.partition(lens, eqx.is_inexact_array)

    def loss(p):
        ax, ay = eqx.combine(p, static).deflection(jnp.array([cx, cx + 0.3]),
                                                    jnp.array([cy, cy - 0.2]))
        return jnp.sum(ax**2 + ay**2)

    grads = jax.grad(loss)(params)
    assert all(np.all(np.isfinite(g)) for g in jax.tree.leaves(grads))


def _mu_jit(cls, **fixed):
    @jax.jit
    def f(q, theta_e):
        return magnification(cls(q=q, theta_E=theta_e, **fixed), 0.9, 0.4)

    return f


def test_out_of_domain_parameters_under_jit_give_nan():
    epl = _mu_jit(EPL, t=1.0, phi=0.0)
    sie = _mu_jit(SIE, phi=0.0)
    m4 = _mu_jit(EllipticalMultipole, m=4, a_m=0.01, phi_m=0.0, phi=0.0)
    for f in (epl, sie, m4):
        assert np.isfinite(f(0.7, 1.0))
        for q, te in ((0.0, 1.0), (-0.5, 1.0), (0.7, 0.0), (0.7, -1.0)):
            assert np.isnan(f(q, te)), (q, te)
    f_t = jax.jit(lambda t: magnification(EPL(theta_E=1.0, t=t, q=0.7, phi=0.0), 0.9, 0.4))
    assert np.isfinite(f_t(1.2)) and np.isnan(f_t(2.0)) and np.isnan(f_t(0.0))
    f_nfw = jax.jit(lambda rs: magnification(NFW(R_s=rs, alpha_Rs=0.5), 0.9, 0.4))
    assert np.isfinite(f_nfw(2.0)) and np.isnan(f_nfw(0.0)) and np.isnan(f_nfw(-1.0))


def test_epl_q_above_one_under_jit_is_the_turned_ellipse():
    # not a finite lie: the series at q > 1 is the ellipse of axis ratio 1/q turned by 90 deg
    x, y = jnp.array([0.9, -0.3, 0.2]), jnp.array([0.4, 0.8, -1.1])
    f = jax.jit(lambda q, phi: EPL(theta_E=1.2, t=1.1, q=q, phi=phi).deflection(x, y))
    a = np.asarray(f(1.5, 0.3))
    b = np.asarray(f(1.0 / 1.5, 0.3 + np.pi / 2))
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)


@pytest.mark.parametrize("cls, kw", [
    (EPL, dict(theta_E=1.0, t=1.0, q=0.7, phi=0.0)),
    (SIE, dict(theta_E=1.0, q=0.7, phi=0.0)),
    (NFW, dict(R_s=1.0, alpha_Rs=0.5)),
    (Shear, dict(gamma=0.05, phi=0.1)),
])
def test_construction_checks_types_and_shapes(cls, kw):
    first = next(iter(kw))
    for bad in ("1.5", True, np.bool_(True), 1.0 + 0.5j, b"1"):
        with pytest.raises(TypeError, match="real number"):
            cls(**{**kw, first: bad})
    with pytest.raises(ValueError, match=f"{first} \\(2,\\)"):
        cls(**{**kw, first: [kw[first], 2 * kw[first]]})
    batch = cls(**{k: np.full(3, v) for k, v in kw.items()}
                | {k: np.zeros(3) for k in ("center_x", "center_y") if hasattr(cls, k)})
    assert np.shape(getattr(batch, first)) == (3,)
    # jax.tree operations and vmap rebuild modules without re-validating
    assert stack([cls(**kw), cls(**kw)]) is not None
    out = jax.vmap(lambda v: getattr(cls(**{**kw, first: v}), first))(jnp.array([0.5, 0.6]))
    assert out.shape == (2,)


def test_epl_accurate_range_is_enforced():
    for q in (0.1, 0.01, 0.0, 1.2):
        with pytest.raises(ValueError, match=r"EPL.q must lie in \[0.2, 1.0\]"):
            EPL(theta_E=1.0, t=1.0, q=q, phi=0.0)
    assert float(EPL(theta_E=1.0, t=1.0, q=0.2, phi=0.0).q) == 0.2
    with pytest.raises(ValueError, match="finite"):
        EPL(theta_E=1.0, t=1.0, q=float("nan"), phi=0.0)
