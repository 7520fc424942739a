"""COOLEST interchange (the strong-lensing community's standard, PyPI ``coolest`` 0.1.11).

:func:`export_coolest` writes a macromodel :class:`~jaxcab.fit.FitResult` as a COOLEST "MAP"
JSON file; :func:`import_coolest` reads such a file (ours or anyone's, where its profiles map
onto jaxcab's) back into jaxcab models and, where it fits the set-up, a
:class:`~jaxcab.fit.MacroModel` parameter dict (a fit's ``init``).

What maps (COOLEST <-> jaxcab):

- lens galaxy ``PEMD`` (theta_E, gamma, q, phi, centre) <-> :class:`~jaxcab.mass.epl.EPL`
  (``gamma = t + 1``; theta_E in lenstronomy's convention, as both use) and ``SIE`` <->
  :class:`~jaxcab.mass.sie.SIE` (import only; a MacroModel needs the PEMD);
- ``ExternalShear`` (gamma_ext, phi_ext) <-> :class:`~jaxcab.mass.shear.Shear`;
- ``Sersic`` (I_eff, theta_eff, n, q, phi, centre) <-> :class:`~jaxcab.light.sersic.Sersic`
  (``amp = I_eff``, the surface brightness at the half-light radius ``R_sersic = theta_eff``;
  jaxcab's exact b_n; note that the ``coolest.api`` evaluator uses lenstronomy's approximate
  b_n = 1.9992 n - 0.3271, which jaxcab's ``b_n="approx"`` reproduces);
- ``Shapelets`` (n_max, beta, centre, amps in lenstronomy's order) <->
  :class:`~jaxcab.light.shapelets.Shapelets`;
- ``LensedPS`` (ra_list, dec_list, amps) <-> the quasar images
  (:class:`~jaxcab.light.point_source.PointSources`);
- lens-light Sérsic components on the lens galaxy (MacroModel ``n_lens_light``).

Angles: COOLEST position angles are degrees east of north in [-90, 90]; jaxcab's are radians
counter-clockwise from +x, x along the image columns (west for a north-up, east-left image, as
COOLEST's x): ``phi_coolest = degrees(phi) + 90`` (mod 180). Multipoles (and curved arcs, hence
a :class:`~jaxcab.fit.CABResult`) have no COOLEST 0.1.11 profile: exporting them raises
``ValueError``.

Values: point estimates are the best fit. Amplitudes (I_eff, shapelet and point-source amps)
are solved linearly by the likelihood, not fit parameters: they are exported when the data
(a :class:`~jaxcab.observation.Observation` or :class:`~jaxcab.mocks.Mock`) are given, else
left without point estimate. With a posterior (``fit.posterior``), each parameter gets
COOLEST's posterior statistics (mean, median, 16th and 84th percentiles) of its draws (the
standard holds no samples). The round trip ``export -> import`` gives back the fitted parameter
dict to floating-point rounding (tested to 1e-12).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from jaxcab._atomic import atomic_path

_DEG = 180.0 / np.pi


def _to_coolest_angle(phi) -> float:
    """jaxcab radians CCW from +x -> COOLEST degrees east of north, in (-90, 90]."""
    a = float(np.degrees(float(phi))) + 90.0
    a = (a + 90.0) % 180.0 - 90.0
    return 90.0 if a == -90.0 else a


def _from_coolest_angle(phi_deg) -> float:
    """COOLEST degrees east of north -> jaxcab radians CCW from +x, in (-pi/2, pi/2]."""
    a = np.radians(float(phi_deg) - 90.0)
    a = (a + np.pi / 2) % np.pi - np.pi / 2
    return float(np.pi / 2 if a == -np.pi / 2 else a)


# ------------------------------------------------------------------------------------ export
def _physical(model, params) -> dict[str, Any]:
    """Physical values (jaxcab units) of a MacroModel parameter dict."""
    from jaxcab.fit.transforms import amplitude_angle, q_phi_from_ellipticity

    p = {k: jnp.asarray(v) for k, v in params.items()}
    q, phi = q_phi_from_ellipticity(p["e_lens"])
    g, phi_ext = amplitude_angle(p["gamma_ext"], 2)
    qs, phis = q_phi_from_ellipticity(p["e_source"])
    out = {
        "lens": dict(theta_E=p["theta_E"], gamma=p["t"] + 1.0, q=q, phi=phi,
                     center_x=p["center_lens"][0], center_y=p["center_lens"][1]),
        "shear": dict(gamma_ext=g, phi_ext=phi_ext),
        "sersic": dict(theta_eff=p["R_sersic"], n=p["n_sersic"], q=qs, phi=phis,
                       center_x=p["source_center"][0], center_y=p["source_center"][1]),
        "shapelets": dict(beta=p["beta_shapelets"], center_x=p["source_center"][0],
                          center_y=p["source_center"][1]),
        "ps": dict(ra_list=p["ps_x"], dec_list=p["ps_y"]),
        "lens_light": [],
    }
    for i in range(model.n_lens_light):
        ql, phil = q_phi_from_ellipticity(p["lens_light_e"][i])
        out["lens_light"].append(dict(
            theta_eff=p["lens_light_R_sersic"][i], n=p["lens_light_n_sersic"][i], q=ql,
            phi=phil, center_x=p["lens_light_center"][0], center_y=p["lens_light_center"][1]))
    return out


def _amplitudes(model, params, data_source) -> dict[str, Any]:
    """Solved amplitudes of the fit on the data: Sérsic I_eff, shapelet amps, PS amps,
    lens-light I_eff."""
    from jaxcab.fit._inputs import fit_inputs
    from jaxcab.likelihood.design import with_amplitudes
    from jaxcab.likelihood.imaging import log_likelihood

    inp = fit_inputs(data_source, check_signal=False)
    problem, data = inp.problem, inp.data
    p = {k: jnp.asarray(v) for k, v in params.items()}
    lens, light, ps = model.build(p)
    res = log_likelihood(problem, data, lens, light, ps)
    light, ps = with_amplitudes(light, ps, res.amplitudes)
    source, lens_light = (light.source, light.lens_light) if model.n_lens_light else (light, None)
    sersic, shapelets = source.components
    out = {"sersic": float(sersic.amp), "shapelets": np.asarray(shapelets.coefficients),
           "ps": np.asarray(ps.amp), "lens_light": []}
    if lens_light is not None:
        comps = getattr(lens_light, "components", (lens_light,))
        out["lens_light"] = [float(c.amp) for c in comps]
    return out


def _set(profile, name: str, value, draws=None, angle: bool = False) -> None:
    conv = _to_coolest_angle if angle else float
    par = profile.parameters[name]
    if np.ndim(value) == 0:
        par.set_point_estimate(conv(value))
    else:
        par.set_point_estimate([conv(v) for v in np.asarray(value)])
    if draws is not None and np.ndim(value) == 0:
        from coolest.template.classes.probabilities import PosteriorStatistics

        d = np.array([conv(v) for v in np.asarray(draws)])
        p16, p50, p84 = np.percentile(d, [16.0, 50.0, 84.0])
        par.set_posterior(PosteriorStatistics(float(np.mean(d)), float(p50), float(p16),
                                              float(p84)))


def _fill(profile, values: dict, draws: dict | None) -> None:
    for name, v in values.items():
        _set(profile, name, v, None if draws is None else draws[name],
             angle=name in ("phi", "phi_ext"))


def export_coolest(
    path: str | Path,
    fit,
    data=None,
    *,
    z_lens: float | None = None,
    z_source: float | None = None,
    origin_radec: tuple[float, float] = (0.0, 0.0),
    name: str = "jaxcab macromodel",
) -> Path:
    """Write the macromodel fit ``fit`` (:class:`~jaxcab.fit.FitResult`, EPL + shear, any
    lens light) to ``path`` (``.json`` added if absent) as a COOLEST "MAP" file; ``data``
    (Observation or Mock): where the amplitudes are solved, and the instrument (pixel size,
    PSF, noise, exposure time) and redshifts come from. ``origin_radec``: the sky position
    (deg) of the jaxcab origin (0, 0), COOLEST's ``coordinates_origin``. Returns the path
    written."""
    from coolest.template.classes.coordinates import CoordinatesOrigin
    from coolest.template.classes.galaxy import Galaxy
    from coolest.template.classes.instrument import Instrument
    from coolest.template.classes.lensing_entity_list import LensingEntityList
    from coolest.template.classes.mass_field import MassField
    from coolest.template.classes.mass_light_model import LightModel, MassModel
    from coolest.template.classes.noise import UniformGaussianNoise
    from coolest.template.classes.observation import Observation as CObservation
    from coolest.template.classes.psf import GaussianPSF as CGaussianPSF
    from coolest.template.json import JSONSerializer
    from coolest.template.standard import COOLEST

    from jaxcab.fit.results import CABResult, FitResult
    from jaxcab.fit.setups import MacroModel
    from jaxcab.imaging.psf import GaussianPSF

    if isinstance(fit, CABResult):
        raise ValueError("COOLEST 0.1.11 has no curved-arc mass profile: a CABResult cannot be "
                         "exported (export the macromodel FitResult that initialised it)")
    if not isinstance(fit, FitResult) or not isinstance(fit.model, MacroModel):
        raise ValueError(f"export_coolest needs a macromodel FitResult, got {type(fit).__name__}")
    if fit.model.multipoles:
        raise ValueError("COOLEST 0.1.11 has no multipole mass profile: only EPL + shear "
                         "(+ lens light) fits can be exported")
    if fit.model.satellite or fit.model.sky:
        raise ValueError("export_coolest covers the main deflector's EPL + shear and Sérsic "
                         "lens light only: a fit with a satellite or a sky level cannot be "
                         "exported")
    model = fit.model
    phys = _physical(model, fit.params)
    draws = None
    if fit.posterior is not None:
        import jax

        samples = {k: jnp.asarray(v) for k, v in fit.posterior.samples.items()}
        draws = jax.vmap(lambda s: _physical(model, s))(samples)
    amps = None if data is None else _amplitudes(model, fit.params, data)
    if data is not None:
        z_lens = z_lens if z_lens is not None else _z(data, "z_lens")
        z_source = z_source if z_source is not None else _z(data, "z_source")
    if z_lens is None or z_source is None:
        raise ValueError("COOLEST needs the redshifts: give z_lens= and z_source= (or data "
                         "that carry them)")

    def sub(key, i=None):
        if draws is None:
            return None
        d = draws[key] if i is None else draws[key][i]
        return {k: np.asarray(v) for k, v in d.items()}

    n_ll = model.n_lens_light
    lens = Galaxy("lens", float(z_lens), light_model=LightModel(*(["Sersic"] * n_ll)),
                  mass_model=MassModel("PEMD"))
    _fill(lens.mass_model[0], phys["lens"], sub("lens"))
    for i in range(n_ll):
        _fill(lens.light_model[i], phys["lens_light"][i], sub("lens_light", i))
        if amps is not None:
            lens.light_model[i].parameters["I_eff"].set_point_estimate(amps["lens_light"][i])
    shear = MassField("external shear", float(z_lens), mass_model=MassModel("ExternalShear"))
    _fill(shear.mass_model[0], phys["shear"], sub("shear"))
    source = Galaxy("source", float(z_source),
                    light_model=LightModel("Sersic", "Shapelets", "LensedPS"))
    sersic, shapelets, lensed_ps = source.light_model
    _fill(sersic, phys["sersic"], sub("sersic"))
    _fill(shapelets, phys["shapelets"], sub("shapelets"))
    shapelets.parameters["n_max"].set_point_estimate(int(model.n_max))
    _fill(lensed_ps, phys["ps"], None)
    if amps is not None:
        sersic.parameters["I_eff"].set_point_estimate(amps["sersic"])
        shapelets.parameters["amps"].set_point_estimate(amps["shapelets"])
        lensed_ps.parameters["amps"].set_point_estimate(np.maximum(amps["ps"], 0.0))

    if data is not None:
        psf = data.psf
        scale = data.frame.pixel_scale
        cpsf = (CGaussianPSF(float(psf.fwhm) / scale, "jaxcab GaussianPSF")
                if isinstance(psf, GaussianPSF) else None)
        instrument = Instrument(scale, name="jaxcab", psf=cpsf)
        observation = CObservation(exposure_time=float(data.noise.t_exp),
                                   noise=UniformGaussianNoise(float(data.noise.sigma_bkg)))
    else:
        instrument, observation = Instrument(0.0, name="jaxcab"), CObservation()
    meta = {"name": name, "jaxcab": {
        "model": "epl_shear", "n_max": int(model.n_max), "n_lens_light": int(n_ll),
        "log_flux_ratios": np.asarray(fit.log_flux_ratios).tolist(),
        "sigma": None if fit.sigma is None else np.asarray(fit.sigma).tolist(),
        "loss": float(fit.loss), "converged": bool(fit.converged)}}
    origin = CoordinatesOrigin(f"{float(origin_radec[0])}d", f"{float(origin_radec[1])}d")
    coolest = COOLEST("MAP", origin, LensingEntityList(lens, shear, source), observation,
                      instrument, metadata=meta)
    path = Path(path).resolve()
    stem = path.with_suffix("") if path.suffix.lower() == ".json" else path
    stem.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(stem.with_suffix(".json")) as tmp:  # whole file or none
        JSONSerializer(str(tmp.with_suffix("")), obj=coolest,
                       check_external_files=False).dump_simple()
    return stem.with_suffix(".json")


def _z(data, name):
    z = getattr(data, name, None)
    if z is None and hasattr(data, "settings"):
        z = data.settings.get(name)
    return z


# ------------------------------------------------------------------------------------ import
@dataclasses.dataclass(frozen=True, eq=False)
class CoolestModel:
    """What :func:`import_coolest` found. ``lens``: the jaxcab lens (all mass profiles of all
    entities, summed); ``source_light``, ``lens_light``: jaxcab light (None if absent);
    ``x_images``, ``y_images``: the lensed point sources (or None); ``model``, ``params``:
    the :class:`~jaxcab.fit.MacroModel` and its parameter dict when the file is PEMD + shear
    with a Sérsic + shapelets source sharing one centre and four images (else None);
    ``z_lens``, ``z_source``; ``metadata``: the file's ``meta``. Amplitudes the file does not
    hold (a fit exported without data) come back as 1 for a Sérsic and None for shapelet
    coefficients: a likelihood solves them anyway."""

    lens: Any
    source_light: Any
    lens_light: Any
    x_images: np.ndarray | None
    y_images: np.ndarray | None
    model: Any
    params: dict | None
    z_lens: float | None
    z_source: float | None
    metadata: dict


def _values(profile) -> dict[str, Any]:
    out = {}
    for name, par in profile.parameters.items():
        pe = getattr(par, "point_estimate", None)
        v = None if pe is None else pe.value
        out[name] = v
    return out


def _need(vals: dict, names, what: str) -> None:
    missing = [n for n in names if vals.get(n) is None]
    if missing:
        raise ValueError(f"COOLEST {what} lacks point estimates for {missing}")


def _order(n_max) -> int:
    """A shapelet order from a file: an integral number in [0, N_MAX_LIMIT], else ValueError."""
    from jaxcab.light.shapelets import N_MAX_LIMIT

    ok = isinstance(n_max, int | float) and not isinstance(n_max, bool) \
        and float(n_max).is_integer() and 0 <= n_max <= N_MAX_LIMIT
    if not ok:
        raise ValueError(f"COOLEST Shapelets n_max must be an integer in [0, {N_MAX_LIMIT}], "
                         f"got {n_max!r}")
    return int(n_max)


def import_coolest(path: str | Path) -> CoolestModel:
    """Read a COOLEST JSON file into jaxcab models (see the module docstring); profiles
    jaxcab has no counterpart for raise ``ValueError`` naming them."""
    from coolest.template.json import JSONSerializer

    from jaxcab.fit.setups import MacroModel
    from jaxcab.fit.transforms import components, ellipticity_from_q_phi
    from jaxcab.light.sersic import Sersic
    from jaxcab.light.shapelets import Shapelets
    from jaxcab.mass.epl import EPL
    from jaxcab.mass.shear import Shear
    from jaxcab.mass.sie import SIE

    path = Path(path).resolve()
    if not path.is_file():
        raise ValueError(f"no COOLEST file at {path}")
    stem = path.with_suffix("")
    try:
        c = JSONSerializer(str(stem), check_external_files=False).load_simple(
            str(path), validate=False)
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as err:
        raise ValueError(f"{path} is not a readable COOLEST file ({type(err).__name__}: "
                         f"{err})") from err

    lenses, src_light, ll_light, ps, z_lens, z_source = [], [], [], None, None, None
    mass_vals, shear_vals, sersic_vals, shp_vals, ll_vals = None, None, None, None, []
    for entity in c.lensing_entities:
        for prof in entity.mass_model:
            v = _values(prof)
            if prof.type == "PEMD":
                _need(v, ("theta_E", "gamma", "q", "phi", "center_x", "center_y"), "PEMD")
                lenses.append(EPL(v["theta_E"], v["gamma"] - 1.0, v["q"],
                                  _from_coolest_angle(v["phi"]), v["center_x"], v["center_y"]))
                mass_vals = v if mass_vals is None else mass_vals
                z_lens = entity.redshift
            elif prof.type == "SIE":
                _need(v, ("theta_E", "q", "phi", "center_x", "center_y"), "SIE")
                lenses.append(SIE(v["theta_E"], v["q"], _from_coolest_angle(v["phi"]),
                                  v["center_x"], v["center_y"]))
                z_lens = entity.redshift
            elif prof.type == "ExternalShear":
                _need(v, ("gamma_ext", "phi_ext"), "ExternalShear")
                lenses.append(Shear(v["gamma_ext"], _from_coolest_angle(v["phi_ext"])))
                shear_vals = v
            else:
                raise ValueError(f"COOLEST mass profile {prof.type!r} has no jaxcab counterpart "
                                 "here (supported: PEMD, SIE, ExternalShear)")
        light_model = getattr(entity, "light_model", None) or []
        is_source = len(getattr(entity, "mass_model", []) or []) == 0
        for prof in light_model:
            v = _values(prof)
            if prof.type == "Sersic":
                _need(v, ("theta_eff", "n", "q", "phi", "center_x", "center_y"), "Sersic")
                s = Sersic(1.0 if v["I_eff"] is None else v["I_eff"], v["theta_eff"], v["n"],
                           v["q"], _from_coolest_angle(v["phi"]), v["center_x"], v["center_y"])
                (src_light if is_source else ll_light).append(s)
                if is_source:
                    sersic_vals = v
                else:
                    ll_vals.append(v)
            elif prof.type == "Shapelets":
                _need(v, ("n_max", "beta", "center_x", "center_y"), "Shapelets")
                v["n_max"] = _order(v["n_max"])
                amps = (None if v["amps"] is None or len(v["amps"]) == 0
                        else jnp.asarray(v["amps"], jnp.float64))
                src_light.append(Shapelets(int(v["n_max"]), v["beta"], v["center_x"],
                                           v["center_y"], amps))
                shp_vals = v
            elif prof.type == "LensedPS":
                _need(v, ("ra_list", "dec_list"), "LensedPS")
                ps = (np.asarray(v["ra_list"], float), np.asarray(v["dec_list"], float))
            else:
                raise ValueError(f"COOLEST light profile {prof.type!r} has no jaxcab "
                                 "counterpart here (supported: Sersic, Shapelets, LensedPS)")
        if is_source and light_model:
            z_source = entity.redshift
    if not lenses:
        raise ValueError(f"{path}: no mass profile found")

    def total(items):
        if not items:
            return None
        out = items[0]
        for it in items[1:]:
            out = out + it
        return out

    model = params = None
    if (mass_vals is not None and shear_vals is not None and sersic_vals is not None
            and shp_vals is not None and ps is not None and len(ps[0]) == 4
            and sersic_vals["center_x"] == shp_vals["center_x"]
            and sersic_vals["center_y"] == shp_vals["center_y"]):
        model = MacroModel(multipoles=False, n_max=int(shp_vals["n_max"]), n_images=4,
                           n_lens_light=len(ll_vals))
        m, s = mass_vals, shear_vals
        params = {
            "theta_E": jnp.asarray(m["theta_E"], jnp.float64),
            "t": jnp.asarray(m["gamma"] - 1.0, jnp.float64),
            "e_lens": ellipticity_from_q_phi(m["q"], _from_coolest_angle(m["phi"])),
            "center_lens": jnp.array([m["center_x"], m["center_y"]], jnp.float64),
            "gamma_ext": components(s["gamma_ext"], _from_coolest_angle(s["phi_ext"]), 2),
            "source_center": jnp.array([sersic_vals["center_x"], sersic_vals["center_y"]],
                                       jnp.float64),
            "R_sersic": jnp.asarray(sersic_vals["theta_eff"], jnp.float64),
            "n_sersic": jnp.asarray(sersic_vals["n"], jnp.float64),
            "e_source": ellipticity_from_q_phi(sersic_vals["q"],
                                               _from_coolest_angle(sersic_vals["phi"])),
            "beta_shapelets": jnp.asarray(shp_vals["beta"], jnp.float64),
            "ps_x": jnp.asarray(ps[0], jnp.float64), "ps_y": jnp.asarray(ps[1], jnp.float64),
        }
        if ll_vals:
            from jaxcab.fit.setups import lens_light_params

            params.update(lens_light_params([
                dict(R_sersic=v["theta_eff"], n_sersic=v["n"], q=v["q"],
                     phi=_from_coolest_angle(v["phi"]), center_x=v["center_x"],
                     center_y=v["center_y"]) for v in ll_vals]))
    return CoolestModel(
        lens=total(lenses), source_light=total(src_light), lens_light=total(ll_light),
        x_images=None if ps is None else ps[0], y_images=None if ps is None else ps[1],
        model=model, params=params, z_lens=z_lens, z_source=z_source,
        metadata=dict(getattr(c, "meta", {}) or {}))
