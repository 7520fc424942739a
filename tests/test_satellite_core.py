"""The satellite's core: a satellite SIS and its Sérsic light centred exactly on a likelihood
sample have a diverging gradient in their centre without a core (a fit locks onto the
sample point, as PSJ1606's did); with the set-up's ``satellite_core`` the likelihood is
smooth there. Also the option's validation and its passage to the CAB."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit._inputs import fit_inputs, truth_source
from jaxcab.fit.macro import satellite_params
from jaxcab.fit.setups import CABModel, MacroModel, macro_params, sample_core
from jaxcab.lensing import ray_shoot
from jaxcab.likelihood import log_likelihood
from jaxcab.mocks import make_mock


@pytest.fixture(scope="module")
def setting():
    m = make_mock("baseline", "cross", 1e4, seed=3, theta_E=1.5, n_pix=90, cutout_size=16,
                  supersampling=1, source="sersic", source_size_scale=0.3)
    inp = fit_inputs(m)
    p = macro_params(m.truth.lens_params, truth_source(m), inp.x_images, inp.y_images,
                     multipoles=False)
    # a satellite on a pixel centre of the first cutout, 0.25" from its quasar image
    xs, ys = np.asarray(inp.problem.x[0]).ravel(), np.asarray(inp.problem.y[0]).ravel()
    target = np.array([inp.x_images[0] + 0.2, inp.y_images[0] + 0.15])
    k = int(np.argmin(np.hypot(xs - target[0], ys - target[1])))
    sat, _, _ = satellite_params({"theta_E": 0.1, "center_x": float(xs[k]),
                                  "center_y": float(ys[k]), "R_sersic": 0.1, "n_sersic": 3.0})
    p = {**{k_: jnp.asarray(v) for k_, v in p.items()}, **sat}
    return inp, p


def _centre_loss(inp, p, core):
    setup = MacroModel(satellite=True, satellite_light=True, satellite_core=core)

    def loss(c):
        return -log_likelihood(inp.problem, inp.data,
                               *setup.build({**p, "satellite_center": c})).log_likelihood

    return jax.jit(loss)


def test_core_makes_the_centre_smooth_on_a_sample_point(setting):
    inp, p = setting
    c0 = p["satellite_center"]
    core = sample_core(inp.problem)
    h = 1e-5

    def fd(f):
        return np.array([(float(f(c0 + h * e)) - float(f(c0 - h * e))) / (2 * h)
                         for e in jnp.eye(2)])

    bare, cored = _centre_loss(inp, p, 0.0), _centre_loss(inp, p, core)
    g_bare, g_cored = np.asarray(jax.grad(bare)(c0)), np.asarray(jax.grad(cored)(c0))
    # without a core the autodiff gradient on the sample point is not the function's slope
    assert np.linalg.norm(g_bare - fd(bare)) > 0.5 * np.linalg.norm(fd(bare))
    np.testing.assert_allclose(g_cored, fd(cored), rtol=1e-4, atol=1e-3)
    # and the loss near the sample point is a smooth bowl or slope, not a cusp: its second
    # difference over a tenth of the core is that of a parabola within 10 %
    d = 0.1 * core
    e = jnp.array([1.0, 0.0])
    f = [float(cored(c0 + k * d * e)) for k in (-2, -1, 0, 1, 2)]
    second_1, second_2 = f[1] - 2 * f[2] + f[3], (f[0] - 2 * f[2] + f[4]) / 4.0
    assert abs(second_1 - second_2) < 0.1 * abs(second_1) + 1e-6


def test_core_option_validation_and_cab_default():
    with pytest.raises(ValueError, match="core"):
        MacroModel(satellite=True, satellite_core=-0.01)
    with pytest.raises(ValueError, match="core"):
        satellite_params({"theta_E": 0.1, "center_x": 0.0, "center_y": 0.0, "core": np.inf})
    entries, light, core = satellite_params({"theta_E": 0.1, "center_x": 0.0,
                                             "center_y": 0.0, "core": 0.004})
    assert core == 0.004 and not light and set(entries) == {"satellite_theta_E",
                                                            "satellite_center"}
    assert satellite_params({"theta_E": 0.1, "center_x": 0.0, "center_y": 0.0})[2] is None
    setup = MacroModel(satellite=True, satellite_light=True, satellite_core=0.004)
    lens_sis = setup.lens({"theta_E": 1.0, "t": 1.0, "e_lens": jnp.zeros(2),
                           "center_lens": jnp.zeros(2), "gamma_ext": jnp.array([0.01, 0.0]),
                           "satellite_theta_E": 0.1,
                           "satellite_center": jnp.array([0.5, 0.5])}).components[-1]
    assert lens_sis.core == 0.004
    cab = CABModel.from_signs([1.0] * 4, [1.0] * 4, [1.0] * 4)
    assert cab.satellite_core == 0.0
    with pytest.raises(ValueError, match="core"):
        dataclasses.replace(cab, satellite_core=-1.0)


def test_sersic_core_smooths_a_source_centred_on_a_traced_ray(setting):
    """The same lock-on in the source plane (J1251's CAB realisations stopped with the source
    centre 1e-13" from a traced ray): ``sersic_core`` makes the loss smooth there."""
    inp, p = setting
    setup = MacroModel(satellite=True, satellite_light=True)
    lens = setup.lens(p)
    bx, by = ray_shoot(lens, inp.problem.x[0], inp.problem.y[0])
    c = np.array([float(np.asarray(bx)[5, 7]), float(np.asarray(by)[5, 7])])
    p = {**p, "source_center": jnp.asarray(c), "n_sersic": jnp.asarray(4.0)}
    h = 1e-6

    def check(core):
        s = dataclasses.replace(setup, sersic_core=core)
        f = jax.jit(lambda c_: -log_likelihood(
            inp.problem, inp.data, *s.build({**p, "source_center": c_})).log_likelihood)
        c0 = p["source_center"]
        g = np.asarray(jax.grad(f)(c0))
        fd = np.array([(float(f(c0 + h * e)) - float(f(c0 - h * e))) / (2 * h)
                       for e in jnp.eye(2)])
        return g, fd

    g, fd = check(0.0)
    assert np.linalg.norm(g - fd) > 0.1 * np.linalg.norm(fd)
    g, fd = check(sample_core(inp.problem))
    # (the source is far from the data's here: a gradient of 2e6 and steep curvature, so the
    # central difference itself is good to ~1e-3)
    np.testing.assert_allclose(g, fd, rtol=5e-3)


def test_fit_cab_takes_a_sersic_core(mock):
    """``fit_cab(sersic_core=)``: "auto" is a quarter sample, a bad value raises before any
    fitting, and the truth start has none by default."""
    from jaxcab.fit import fit_cab
    from jaxcab.fit._init import cab_init

    images = np.asarray(mock.model)[None]
    with pytest.raises(ValueError, match="sersic_core"):
        fit_cab(mock, images=images, sersic_core="big")
    r = fit_cab(mock, images=images, sersic_core="auto", max_steps=3)
    assert r.model.sersic_core == sample_core(fit_inputs(mock).problem) > 0
    assert cab_init(mock, "truth")[0].sersic_core == 0.0


def test_sample_distances_see_a_source_centre_on_a_traced_ray(setting):
    from jaxcab.fit.checks import sample_distances

    inp, p = setting
    setup = MacroModel(satellite=True, satellite_light=True)
    bx, by = ray_shoot(setup.lens(p), inp.problem.x[1], inp.problem.y[1])
    c = np.array([float(np.asarray(bx)[4, 9]), float(np.asarray(by)[4, 9])])
    on = sample_distances(setup, inp.problem, {**p, "source_center": jnp.asarray(c)})
    assert on.source < 1e-12 and np.isnan(on.lens_light)
    off = sample_distances(setup, inp.problem, {**p, "source_center": jnp.asarray(c + 1e-4)})
    assert 1e-6 < off.source <= np.hypot(1e-4, 1e-4) + 1e-15
