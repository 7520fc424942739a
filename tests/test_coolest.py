"""COOLEST interchange (jaxcab.io.coolest): exact round trips of a macromodel fit, the
conventions checked against coolest's own profile evaluators (coolest.api), posterior
statistics, amplitudes from the data, clear errors."""

import dataclasses
import json

import jax.numpy as jnp
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit.results import CABResult, FitResult
from jaxcab.fit.setups import MacroModel, lens_light_params, source_params
from jaxcab.fit.transforms import components, ellipticity_from_q_phi
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel
from jaxcab.imaging.psf import GaussianPSF
from jaxcab.io.coolest import export_coolest, import_coolest
from jaxcab.light.sersic import Sersic
from jaxcab.observation import make_observation

XS, YS = np.array([0.6, -0.4, -0.5, 0.3]), np.array([0.2, 0.55, -0.35, -0.6])


def _params(phi_lens=0.4, phi_ext=-1.0):
    p = {"theta_E": 0.62, "t": 0.93, "e_lens": ellipticity_from_q_phi(0.7, phi_lens),
         "center_lens": jnp.array([0.01, -0.02]), "gamma_ext": components(0.05, phi_ext, 2),
         **source_params(0.2, 1.5, 0.8, 1.2, 0.03, 0.04, 0.1), "ps_x": XS, "ps_y": YS}
    return {k: np.asarray(v, dtype=float) for k, v in p.items()}


def _fit(model=None, params=None, posterior=None):
    return FitResult(model or MacroModel(), params or _params(), {}, np.ones(4), np.zeros(6),
                     0.0, True, np.zeros(1), np.ones(1, bool), np.zeros(1), 0.0, 0.0, 0.0,
                     posterior=posterior)


def _obs():
    frame = PixelGrid(40, 40, 0.05)
    xx, yy = (np.asarray(a) for a in frame.coordinates())
    img = sum(a * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * 0.06**2))
              for a, x, y in zip((4.0, 3.0, 2.0, 1.0), XS, YS, strict=True))
    return make_observation(img + 0.05 * np.exp(-(xx**2 + yy**2) / 0.1), frame,
                            GaussianPSF(0.06), NoiseModel(0.01, 900.0), x_images=XS,
                            y_images=YS, cutout_size=10, z_lens=0.5, z_source=2.0)


@pytest.mark.parametrize("phi_lens, phi_ext", [(0.4, -1.0), (-1.4, 1.5), (0.0, 0.0)])
def test_round_trip_is_exact(tmp_path, phi_lens, phi_ext):
    fit = _fit(params=_params(phi_lens, phi_ext))
    path = export_coolest(tmp_path / "fit.json", fit, z_lens=0.5, z_source=2.0)
    assert path.suffix == ".json" and json.loads(path.read_text())["mode"] == "MAP"
    back = import_coolest(path)
    assert back.model == fit.model and (back.z_lens, back.z_source) == (0.5, 2.0)
    assert set(back.params) == set(fit.params)
    for k, v in fit.params.items():
        np.testing.assert_allclose(back.params[k], v, rtol=0, atol=1e-12, err_msg=k)
    np.testing.assert_array_equal(back.x_images, XS)
    assert back.metadata["jaxcab"]["model"] == "epl_shear"


def test_conventions_match_coolest_api(tmp_path):
    """The exported numbers, fed to coolest's own evaluators, give jaxcab's deflections and
    surface brightness: the angle, slope and Einstein-radius conventions agree."""
    from coolest.api.profiles.light import Sersic as ApiSersic
    from coolest.api.profiles.mass import PEMD, ExternalShear

    fit = _fit()
    path = export_coolest(tmp_path / "fit.json", fit, z_lens=0.5, z_source=2.0)
    ents = json.loads(path.read_text())["lensing_entities"]

    def values(entity, kind, k=0):
        prof = ents[entity][kind][k]
        return {n: v["point_estimate"]["value"] for n, v in prof["parameters"].items()}

    rng = np.random.default_rng(1)
    x, y = rng.uniform(-1.5, 1.5, (2, 50))
    lens = fit.lens
    epl, shear = lens.components
    ax, ay = PEMD().deflection(x, y, **values(0, "mass_model"))
    jx, jy = epl.deflection(jnp.asarray(x), jnp.asarray(y))
    np.testing.assert_allclose(ax, jx, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ay, jy, rtol=0, atol=1e-8)
    ax, ay = ExternalShear().deflection(x, y, **values(1, "mass_model"))
    jx, jy = shear.deflection(jnp.asarray(x), jnp.asarray(y))
    np.testing.assert_allclose(ax, jx, rtol=0, atol=1e-13)
    np.testing.assert_allclose(ay, jy, rtol=0, atol=1e-13)
    v = values(2, "light_model")
    v["I_eff"] = 2.0
    p = fit.params
    q, phi = 0.8, 1.2
    ours = Sersic(2.0, p["R_sersic"], p["n_sersic"], q, phi, *p["source_center"], b_n="approx")
    np.testing.assert_allclose(ApiSersic().evaluate_surface_brightness(x, y, **v),
                               ours.surface_brightness(jnp.asarray(x), jnp.asarray(y)),
                               rtol=1e-12)


def test_amplitudes_lens_light_and_posterior(tmp_path):
    from jaxcab.fit.sample import Posterior

    model = MacroModel(n_lens_light=1)
    p = _params()
    p.update({k: np.asarray(v) for k, v in lens_light_params(
        [dict(R_sersic=0.3, n_sersic=3.0, q=0.9, phi=0.2, center_x=0.0, center_y=0.0)]).items()})
    n = 40
    rng = np.random.default_rng(0)
    samples = {k: np.broadcast_to(v, (n, *np.shape(v))).copy() for k, v in p.items()}
    samples["theta_E"] = 0.62 + 0.01 * rng.normal(size=n)
    post = Posterior(samples, np.zeros((n, 1)), np.ones((n, 4)), np.zeros((n, 6)),
                     np.zeros(n), 0.8, 0, np.zeros(n, bool), np.ones(n), 0.1, *[np.ones(1)] * 4,
                     0.0, 0.0)
    obs = _obs()
    path = export_coolest(tmp_path / "fit", _fit(model, p, post), obs)
    content = json.loads(path.read_text())
    pemd = content["lensing_entities"][0]["mass_model"][0]["parameters"]["theta_E"]
    stats = pemd["posterior_stats"]
    assert stats["median"] == pytest.approx(np.median(samples["theta_E"]), rel=1e-14)
    assert stats["percentile_16th"] == pytest.approx(np.percentile(samples["theta_E"], 16))
    back = import_coolest(path)
    assert back.model == model and (back.z_lens, back.z_source) == (0.5, 2.0)
    for k, v in p.items():
        np.testing.assert_allclose(back.params[k], v, rtol=0, atol=1e-12, err_msg=k)
    # the amplitudes are those the likelihood solves on the data
    from jaxcab.fit._inputs import _problem_and_data
    from jaxcab.likelihood.design import with_amplitudes
    from jaxcab.likelihood.imaging import log_likelihood

    _, problem, data = _problem_and_data(obs)
    lens, light, ps = model.build({k: jnp.asarray(v) for k, v in p.items()})
    res = log_likelihood(problem, data, lens, light, ps)
    light, _ = with_amplitudes(light, ps, res.amplitudes)
    sersic, shapelets = back.source_light.components
    assert float(sersic.amp) == pytest.approx(float(light.source.components[0].amp), rel=1e-14)
    np.testing.assert_allclose(shapelets.coefficients, light.source.components[1].coefficients,
                               rtol=1e-14)
    assert float(back.lens_light.amp) == pytest.approx(float(light.lens_light.amp), rel=1e-14)


def test_errors(tmp_path):
    with pytest.raises(ValueError, match="multipole"):
        export_coolest(tmp_path / "a", _fit(MacroModel(multipoles=True)), z_lens=0.5,
                       z_source=2.0)
    cab = CABResult(*([None] * 13))
    with pytest.raises(ValueError, match="curved-arc"):
        export_coolest(tmp_path / "a", cab, z_lens=0.5, z_source=2.0)
    with pytest.raises(ValueError, match="redshifts"):
        export_coolest(tmp_path / "a", _fit())
    with pytest.raises(ValueError, match="no COOLEST file"):
        import_coolest(tmp_path / "missing.json")
    path = export_coolest(tmp_path / "fit.json", _fit(), z_lens=0.5, z_source=2.0)
    content = json.loads(path.read_text())
    content["lensing_entities"][1]["mass_model"][0]["type"] = "NFW"
    content["lensing_entities"][1]["mass_model"][0]["parameters"] = {}
    bad = tmp_path / "nfw.json"
    bad.write_text(json.dumps(content))
    with pytest.raises(ValueError, match="NFW"):
        import_coolest(bad)
    assert dataclasses.is_dataclass(import_coolest(path))


def _with_value(content, key, value):
    """The COOLEST dict with every parameter ``key``'s point estimate set to ``value``."""
    def walk(obj):
        if isinstance(obj, dict):
            for k, v in obj.items():
                if k == key and isinstance(v, dict) and "point_estimate" in v:
                    v["point_estimate"]["value"] = value
                walk(v)
        elif isinstance(obj, list):
            for v in obj:
                walk(v)
    walk(content)
    return content


@pytest.mark.parametrize("key, value, match", [
    ("gamma_ext", -0.1, "not a readable COOLEST file"),
    ("n_max", 1e9, r"n_max must be an integer in \[0, 100\]"),
    ("n_max", 4.5, "n_max must be an integer"),
    ("n_max", -1, "n_max must be an integer|not a readable"),
])
def test_absurd_values_are_refused(tmp_path, key, value, match):
    path = export_coolest(tmp_path / "fit.json", _fit(), z_lens=0.5, z_source=2.0)
    assert [p.name for p in tmp_path.iterdir()] == ["fit.json"]  # atomic: no temporary left
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_with_value(json.loads(path.read_text()), key, value)))
    with pytest.raises(ValueError, match=match):
        import_coolest(bad)
