"""The two fit set-ups (paper §3.2) as pure maps: named parameters -> the likelihood's models.

- :class:`MacroModel`: EPL + external shear (+ optionally elliptical multipoles m = 1, 3, 4
  on the EPL's reference ellipse: its q, phi, theta_E and centre) shared by all cutouts; a
  Sérsic + shapelets (``n_max``) source with one centre; free point-source positions.
- :class:`CABModel`: one :class:`~jaxcab.mass.curved_arc.CurvedArcSIE` per cutout (image k
  belongs to cutout k), theta0 anchored at the fitted quasar image positions (the point-source
  positions), per-cutout stretches, curvature, direction and dtan_lambda_tan; one shared
  source as above. ``deflector="sis"``: :class:`~jaxcab.mass.curved_arc.CurvedArcSIS`
  (dtan_lambda_tan = 0, not a parameter); ``deflector="tan3"``:
  :class:`~jaxcab.mass.curved_arc_tan3.CurvedArcTan3` (also ``d2tan_lambda_tan``,
  ``d3tan_lambda_tan``).

CAB shift alpha0 (a choice): alpha0_k = theta_k - beta_q with a *fixed* quasar
source position beta_q (``CABModel.quasar_source``). Then every quasar image maps exactly to
beta_q (the lens equation holds by construction, the image-position term vanishes), and
beta_q is not fitted because of the prismatic degeneracy: moving beta_q and the source centre
together by the same vector leaves every pixel unchanged, so a free beta_q would be a flat
direction. beta_q is set to the initial guess's quasar source position, so that the source
centre keeps its meaning (the host centre in the source plane of the initial lens).

Parameter names (constrained values; transforms from :mod:`jaxcab.fit.transforms`):

- lens (macro): ``theta_E`` (arcsec, log), ``t`` (slope, in (0.1, 1.9)), ``e_lens`` (e1, e2),
  ``center_lens`` (x, y), ``gamma_ext`` (gamma cos 2 phi, gamma sin 2 phi), and with
  multipoles ``multipole_1``, ``multipole_3``, ``multipole_4`` (a_m cos m phi_m,
  a_m sin m phi_m; phi_m from the ellipse's major axis);
- lens (CAB), arrays of 4: ``lambda_rad``, ``lambda_tan``, ``s_tan`` (signed, the sign of the
  initial value kept, log |.| fitted), ``phi_tan`` (rad), ``dtan_lambda_tan`` (1/arcsec;
  not with ``"sis"``), ``d2tan_lambda_tan`` (1/arcsec²), ``d3tan_lambda_tan`` (1/arcsec³)
  (only with ``"tan3"``);
- source: ``source_center`` (x, y), ``R_sersic`` (arcsec, log), ``n_sersic`` (in (0.5, 8)),
  ``e_source`` (e1, e2), ``beta_shapelets`` (arcsec, log);
- quasar images: ``ps_x``, ``ps_y`` (arcsec, arrays of 4; amplitudes are solved linearly);
- lens light (both set-ups, only with ``n_lens_light = L > 0``; default 0, none): ``L``
  elliptical Sérsic components of the deflector, unlensed, sharing ``lens_light_center``
  (x, y; free, not tied to the mass centre), with ``lens_light_R_sersic`` (L,) (arcsec, log),
  ``lens_light_n_sersic`` (L,) (in (0.5, 8)), ``lens_light_e`` (L, 2) (e1, e2); their
  amplitudes are solved linearly with the source's and the quasars'
  (:class:`~jaxcab.likelihood.lens_light.SourceAndLensLight`). In the CAB set-up one global
  lens-light model serves all cutouts (each evaluates it in its own sky coordinates). Add
  it to a set-up and its parameters with :func:`with_lens_light`;
- satellite (macro, ``satellite=True``): an SIS ``satellite_theta_E`` (arcsec, log) at
  ``satellite_center`` (x, y); its light (``satellite_light=True``, macro and CAB): a
  circular Sérsic at ``satellite_center`` with ``satellite_light_R_sersic`` (arcsec, log) and
  ``satellite_light_n_sersic`` (in (0.5, 8)), its amplitude solved linearly after the lens
  light's; both with the set-up's static ``satellite_core`` (arcsec,
  :data:`CORE_SAMPLES`); the source's and the lens light's Sérsics with ``sersic_core``;
- sky (both set-ups, ``sky=True``): a :class:`~jaxcab.light.uniform.Uniform` level, one
  linear amplitude after the others and no parameter, shared by all cutouts (the residual
  background of a real image).
"""

from __future__ import annotations

import abc
import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxcab._checks import check_core, is_int
from jaxcab.fit.priors import GaussianPrior, as_priors, prior_residuals
from jaxcab.fit.transforms import (
    Ellipticity,
    Identity,
    Interval,
    ParameterSpace,
    Params,
    Positive,
    SignedLog,
    amplitude_angle,
    components,
    ellipticity_from_q_phi,
    q_phi_from_ellipticity,
)
from jaxcab.lensing import curved_arc_quantities, magnification, ray_shoot
from jaxcab.light.point_source import PointSources
from jaxcab.light.sersic import Sersic
from jaxcab.light.shapelets import Shapelets
from jaxcab.light.uniform import Uniform
from jaxcab.likelihood.lens_light import SourceAndLensLight
from jaxcab.likelihood.problem import PerCutout
from jaxcab.mass.curved_arc import CurvedArcSIE, CurvedArcSIS
from jaxcab.mass.curved_arc_tan3 import CurvedArcTan3
from jaxcab.mass.epl import EPL
from jaxcab.mass.multipoles import EllipticalMultipole
from jaxcab.mass.shear import Shear
from jaxcab.mass.sis import SIS
from jaxcab.stats import log_flux_ratios
from jaxcab.vocabulary import CAB_DEFLECTORS

MULTIPOLE_ORDERS = (1, 3, 4)
T_RANGE = (0.1, 1.9)
N_SERSIC_RANGE = (0.5, 8.0)


def _source_transforms(n_images: int):
    tr = {
        "source_center": Identity(),
        "R_sersic": Positive(),
        "n_sersic": Interval(*N_SERSIC_RANGE),
        "e_source": Ellipticity(),
        "beta_shapelets": Positive(),
        "ps_x": Identity(),
        "ps_y": Identity(),
    }
    shapes = {"source_center": (2,), "R_sersic": (), "n_sersic": (), "e_source": (2,),
              "beta_shapelets": (), "ps_x": (n_images,), "ps_y": (n_images,)}
    return tr, shapes


def _lens_light_transforms(n: int):
    if n == 0:
        return {}, {}
    tr = {"lens_light_center": Identity(), "lens_light_R_sersic": Positive(),
          "lens_light_n_sersic": Interval(*N_SERSIC_RANGE), "lens_light_e": Ellipticity()}
    shapes = {"lens_light_center": (2,), "lens_light_R_sersic": (n,),
              "lens_light_n_sersic": (n,), "lens_light_e": (n, 2)}
    return tr, shapes


#: the default soft core of a satellite's SIS and Sérsic light (and, where asked for, of the
#: source's and lens light's Sérsics), in units of the likelihood's sample spacing (pixel /
#: supersampling; :func:`sample_core`): a profile centred on a sample point (a pixel centre,
#: or for the source a traced ray) is then smooth. Without one the gradient in its centre
#: diverges there (Sérsic n > 1, SIS) and a fit locks onto the sample point. The satellite's
#: deflection and shear at a distance r change by O(core / r) of its own, a Sérsic's light
#: by O(core² / R_sersic²) (:class:`~jaxcab.light.sersic.Sersic`)
CORE_SAMPLES = 0.25


def sample_core(problem) -> float:
    """:data:`CORE_SAMPLES` sample spacings of ``problem`` (a
    :class:`~jaxcab.likelihood.problem.CutoutProblem`), in arcsec."""
    return CORE_SAMPLES * problem.pixel_scale / problem.supersampling


def core_option(core, problem) -> float:
    """A ``sersic_core`` option in arcsec: a number >= 0 as is, ``"auto"``
    :func:`sample_core` of ``problem``; ``ValueError`` otherwise."""
    if isinstance(core, str):
        if core != "auto":
            raise ValueError(f"sersic_core must be a number >= 0 (arcsec) or 'auto', got "
                             f"{core!r}")
        return sample_core(problem)
    check_core("sersic", core)
    return float(core)


#: the parameters of a satellite's light (:func:`build_satellite_light`)
SATELLITE_LIGHT_KEYS = ("satellite_center", "satellite_light_R_sersic",
                        "satellite_light_n_sersic")


def _satellite_transforms(mass: bool, light: bool):
    tr, shapes = {}, {}
    if mass or light:
        tr["satellite_center"], shapes["satellite_center"] = Identity(), (2,)
    if mass:
        tr["satellite_theta_E"], shapes["satellite_theta_E"] = Positive(), ()
    if light:
        tr.update(satellite_light_R_sersic=Positive(),
                  satellite_light_n_sersic=Interval(*N_SERSIC_RANGE))
        shapes.update(satellite_light_R_sersic=(), satellite_light_n_sersic=())
    return tr, shapes


def _check_n_lens_light(owner: str, n) -> None:
    if not is_int(n) or n < 0:
        raise ValueError(f"{owner}.n_lens_light must be an integer >= 0, got {n!r}")


def check_n_max(owner: str, n) -> None:
    """``ValueError`` unless the shapelet order ``n`` is an integer >= 0."""
    if not is_int(n) or n < 0:
        raise ValueError(f"{owner}.n_max (the source's shapelet order) must be an integer "
                         f">= 0, got {n!r}")


def build_lens_light(params: Params, n: int, core: float = 0.0):
    """The ``n`` lens-light Sérsic components (unit amplitudes: solved linearly; ``core``:
    their soft core, arcsec, see :class:`~jaxcab.light.sersic.Sersic`)."""
    cx, cy = params["lens_light_center"][0], params["lens_light_center"][1]
    q, phi = q_phi_from_ellipticity(params["lens_light_e"])
    light = None
    for i in range(n):
        c = Sersic(1.0, params["lens_light_R_sersic"][i], params["lens_light_n_sersic"][i],
                   q[i], phi[i], cx, cy, core=core)
        light = c if light is None else light + c
    return light


def build_satellite_light(params: Params, core: float = 0.0) -> Sersic:
    """The satellite's light: a circular Sérsic at ``satellite_center`` (unit amplitude;
    ``core``: its soft core, arcsec, see :class:`~jaxcab.light.sersic.Sersic`)."""
    c = params["satellite_center"]
    return Sersic(1.0, params["satellite_light_R_sersic"], params["satellite_light_n_sersic"],
                  1.0, 0.0, c[0], c[1], core=core)


def build_light(params: Params, setup: AbstractSetup):
    """The likelihood's ``source_light`` of ``setup``: the source, with the unlensed light if
    any (the ``n_lens_light`` Sérsics of the main deflector, the satellite's, then the sky
    level); the Sérsics with the set-up's cores (``sersic_core``, ``satellite_core``)."""
    core = setup.sersic_core
    source = build_source(params, setup.n_max, core)
    parts = [build_lens_light(params, setup.n_lens_light, core)] if setup.n_lens_light else []
    if setup.satellite_light:
        parts.append(build_satellite_light(params, setup.satellite_core))
    if setup.sky:
        parts.append(Uniform(1.0))
    if not parts:
        return source
    light = parts[0]
    for p in parts[1:]:
        light = light + p
    return SourceAndLensLight(source, light)


def lens_light_params(components) -> Params:
    """Lens-light entries of a parameter dict from a sequence of components, each a dict
    (``R_sersic``, ``n_sersic``, ``q``, ``phi``, ``center_x``, ``center_y``; other keys such
    as ``amp`` are ignored) or a :class:`~jaxcab.light.sersic.Sersic`. The components share
    one centre: that of the first (``ValueError`` if they differ by more than 1e-9")."""
    comps = list(components)
    if not comps:
        raise ValueError("lens_light_params needs at least one component")
    rows = []
    for c in comps:
        if isinstance(c, Sersic):
            c = dict(R_sersic=c.R_sersic, n_sersic=c.n_sersic, q=c.q, phi=c.phi,
                     center_x=c.center_x, center_y=c.center_y)
        if not isinstance(c, dict):
            raise ValueError(f"lens-light components must be dicts or Sersic, got {type(c)}")
        rows.append({k: float(c[k]) for k in ("R_sersic", "n_sersic", "q", "phi",
                                              "center_x", "center_y")})
    centres = np.array([[r["center_x"], r["center_y"]] for r in rows])
    if np.any(np.abs(centres - centres[0]) > 1e-9):
        raise ValueError(f"lens-light components must share one centre, got {centres.tolist()}")
    e = [ellipticity_from_q_phi(r["q"], r["phi"]) for r in rows]
    return {
        "lens_light_center": jnp.asarray(centres[0], jnp.float64),
        "lens_light_R_sersic": jnp.array([r["R_sersic"] for r in rows], jnp.float64),
        "lens_light_n_sersic": jnp.array([r["n_sersic"] for r in rows], jnp.float64),
        "lens_light_e": jnp.stack(e).astype(jnp.float64),
    }


def with_lens_light(model, params: Params, components):
    """``(model', params')``: a :class:`MacroModel` or :class:`CABModel` with
    ``n_lens_light = len(components)`` and the lens-light entries
    (:func:`lens_light_params`) added to ``params`` (e.g. a mock's
    ``settings["lens_light"]`` for ``init="truth"``-style tests)."""
    if not isinstance(model, AbstractSetup):
        raise TypeError(f"model must be a MacroModel or CABModel, got {type(model).__name__}")
    entries = lens_light_params(components)
    n = int(entries["lens_light_R_sersic"].shape[0])
    base = {k: v for k, v in params.items() if not k.startswith("lens_light_")}
    return dataclasses.replace(model, n_lens_light=n), {**base, **entries}


def build_source(params: Params, n_max: int, core: float = 0.0):
    """Sérsic + shapelets sharing ``source_center`` (unit amplitudes: solved linearly;
    ``core``: the Sérsic's soft core, arcsec)."""
    cx, cy = params["source_center"][0], params["source_center"][1]
    q, phi = q_phi_from_ellipticity(params["e_source"])
    sersic = Sersic(1.0, params["R_sersic"], params["n_sersic"], q, phi, cx, cy, core=core)
    return sersic + Shapelets(n_max, params["beta_shapelets"], cx, cy)


def build_point_sources(params: Params) -> PointSources:
    return PointSources(params["ps_x"], params["ps_y"], jnp.ones_like(params["ps_x"]))


def source_params(R_sersic, n_sersic, q, phi, center_x, center_y, beta_shapelets) -> Params:
    """The source entries of a parameter dict from physical values."""
    return {
        "source_center": jnp.array([center_x, center_y], dtype=jnp.float64),
        "R_sersic": jnp.asarray(R_sersic, jnp.float64),
        "n_sersic": jnp.asarray(n_sersic, jnp.float64),
        "e_source": ellipticity_from_q_phi(q, phi),
        "beta_shapelets": jnp.asarray(beta_shapelets, jnp.float64),
    }


class AbstractSetup(eqx.Module):
    """A fit set-up: a pure map from named constrained parameters to the likelihood's
    models, which also owns its predictions. Subclasses give ``space`` (the parameters and
    their transforms), ``lens(params)`` and ``magnifications(params)``, and the static fields
    ``n_max`` (the source's shapelet order), ``n_lens_light`` (lens-light components),
    ``satellite_light``, ``satellite_core`` and ``sersic_core`` (the soft cores, arcsec, of
    the satellite and of the source's and lens light's Sérsics) and ``sky`` (a flat
    background level; fields of the subclasses, not declared here, so that each keeps its
    field order)."""

    @property
    @abc.abstractmethod
    def space(self) -> ParameterSpace:
        """The :class:`~jaxcab.fit.transforms.ParameterSpace` of the set-up."""

    @abc.abstractmethod
    def lens(self, params: Params):
        """The lens of the likelihood."""

    @abc.abstractmethod
    def magnifications(self, params: Params) -> Float[Array, " n_images"]:
        """|mu| of each image (one parameter point, not a batch)."""

    def log_flux_ratios(self, params: Params) -> Float[Array, " 6"]:
        """``[F01, F02, F03, F12, F13, F23]`` = ln|mu_i| - ln|mu_j| (one parameter point)."""
        return log_flux_ratios(self.magnifications(params))

    def gauge_residuals(self, u, u_ref) -> Float[Array, " k"]:
        """Residuals pinning exactly flat directions of the loss (none unless the set-up has
        one): the penalty is half their sum of squares."""
        return jnp.zeros((0,))

    def prior_residuals(self, params: Params) -> Float[Array, " k"]:
        """Residuals of the set-up's priors on physical quantities (none unless it has
        :class:`~jaxcab.fit.priors.GaussianPrior` s): ``-log prior`` is half their sum of
        squares, up to a constant."""
        return prior_residuals(getattr(self, "priors", ()), params)

    def penalty_residuals(self, u, u_ref, params: Params | None = None) -> Float[Array, " k"]:
        """The gauge and prior residuals (``params`` = ``space.to_constrained(u)``, computed
        if not given)."""
        params = self.space.to_constrained(u) if params is None else params
        return jnp.concatenate([self.gauge_residuals(u, u_ref), self.prior_residuals(params)])

    def penalty(self, u, u_ref, params: Params | None = None):
        """``0.5 * sum(penalty_residuals²)``: the loss term of the set-up's flat directions
        and priors."""
        return 0.5 * jnp.sum(self.penalty_residuals(u, u_ref, params) ** 2)

    def build(self, params: Params):
        """``(lens, source_light, point_sources)`` for :func:`jaxcab.likelihood.log_likelihood`
        (``source_light`` a :class:`~jaxcab.likelihood.lens_light.SourceAndLensLight` with
        lens light)."""
        return self.lens(params), build_light(params, self), build_point_sources(params)


class MacroModel(AbstractSetup):
    """EPL + shear (+ multipoles m = 1, 3, 4 with ``multipoles=True``; + a satellite SIS
    with ``satellite=True``, its light a circular Sérsic at its centre with
    ``satellite_light=True``; ``satellite_core``: the core of both, arcsec, see
    :data:`CORE_SAMPLES`), Sérsic + shapelets (``n_max``) source, ``n_images`` free point
    sources; ``priors``: :class:`~jaxcab.fit.priors.GaussianPrior` s on physical quantities.
    :meth:`build` maps a parameter dict (names in the module docstring) to
    ``(lens, source_light, point_sources)``."""

    multipoles: bool = eqx.field(static=True, default=False)
    n_max: int = eqx.field(static=True, default=5)
    n_images: int = eqx.field(static=True, default=4)
    n_lens_light: int = eqx.field(static=True, default=0)
    satellite: bool = eqx.field(static=True, default=False)
    satellite_light: bool = eqx.field(static=True, default=False)
    satellite_core: float = eqx.field(static=True, default=0.0)
    sersic_core: float = eqx.field(static=True, default=0.0)
    sky: bool = eqx.field(static=True, default=False)
    priors: tuple[GaussianPrior, ...] = eqx.field(static=True, default=(),
                                                   converter=as_priors)

    def __check_init__(self):
        _check_n_lens_light("MacroModel", self.n_lens_light)
        check_n_max("MacroModel", self.n_max)
        if self.satellite_light and not self.satellite:
            raise ValueError("MacroModel: satellite_light=True needs satellite=True (its light "
                             "is centred on the satellite's mass)")
        check_core("MacroModel.satellite", self.satellite_core)
        check_core("MacroModel.sersic", self.sersic_core)
        names = self.space.names
        for p in self.priors:
            if p.entry not in names:
                raise ValueError(f"MacroModel: a prior on {p.quantity!r} needs the parameter "
                                 f"{p.entry!r}, which this set-up does not have (multipoles="
                                 f"{self.multipoles}, satellite={self.satellite})")

    @property
    def space(self) -> ParameterSpace:
        tr, shapes = _source_transforms(self.n_images)
        ll_tr, ll_shapes = _lens_light_transforms(self.n_lens_light)
        tr.update(ll_tr)
        shapes.update(ll_shapes)
        tr.update(theta_E=Positive(), t=Interval(*T_RANGE), e_lens=Ellipticity(),
                  center_lens=Identity(), gamma_ext=Identity())
        shapes.update(theta_E=(), t=(), e_lens=(2,), center_lens=(2,), gamma_ext=(2,))
        if self.multipoles:
            for m in MULTIPOLE_ORDERS:
                tr[f"multipole_{m}"] = Identity()
                shapes[f"multipole_{m}"] = (2,)
        sat_tr, sat_shapes = _satellite_transforms(self.satellite, self.satellite_light)
        tr.update(sat_tr)
        shapes.update(sat_shapes)
        return ParameterSpace.create(tr, shapes)

    def lens(self, params: Params):
        q, phi = q_phi_from_ellipticity(params["e_lens"])
        cx, cy = params["center_lens"][0], params["center_lens"][1]
        gamma, phi_ext = amplitude_angle(params["gamma_ext"], 2)
        lens = EPL(params["theta_E"], params["t"], q, phi, cx, cy) + Shear(gamma, phi_ext)
        if self.multipoles:
            for m in MULTIPOLE_ORDERS:
                a_m, phi_m = amplitude_angle(params[f"multipole_{m}"], m)
                lens = lens + EllipticalMultipole(m, a_m, phi_m, q, phi, params["theta_E"],
                                                  cx, cy)
        if self.satellite:
            c = params["satellite_center"]
            lens = lens + SIS(params["satellite_theta_E"], c[0], c[1], core=self.satellite_core)
        return lens

    def magnifications(self, params: Params) -> Float[Array, " n_images"]:
        """|mu| of the lens at the point-source positions."""
        return jnp.abs(magnification(self.lens(params), params["ps_x"], params["ps_y"]))


def macro_params(lens_params, source: Params, x_images, y_images, *, multipoles: bool) -> Params:
    """A :class:`MacroModel` parameter dict from mock-style lens parameters
    (:class:`~jaxcab.mocks.lens_sampling.MockLensParams`), source entries
    (:func:`source_params`) and image positions. Multipoles absent from ``lens_params`` start
    at a small non-zero amplitude (1e-3: at exactly 0 the polar map has zero gradient)."""
    m = lens_params.macro
    p = {
        "theta_E": jnp.asarray(m.theta_E, jnp.float64),
        "t": jnp.asarray(m.t, jnp.float64),
        "e_lens": ellipticity_from_q_phi(m.q, m.phi),
        "center_lens": jnp.array([m.center_x, m.center_y], dtype=jnp.float64),
        "gamma_ext": components(max(m.gamma_ext, 1e-4), m.phi_ext, 2),
        "ps_x": jnp.asarray(x_images, jnp.float64),
        "ps_y": jnp.asarray(y_images, jnp.float64),
        **source,
    }
    if multipoles:
        mp = lens_params.multipoles
        for order in MULTIPOLE_ORDERS:
            if mp is None:
                p[f"multipole_{order}"] = jnp.array([1e-3, 0.0])
            else:
                a, ph = getattr(mp, f"a{order}"), getattr(mp, f"phi{order}")
                a, ph = (a, ph) if abs(a) > 1e-4 else (1e-3, 0.0)
                p[f"multipole_{order}"] = components(a, ph, order)
    return p


# ----------------------------------------------------------------------------------- CAB
#: rms of the CAB gauge term (mean log|lambda_rad| about the initial guess): see
#: :meth:`CABModel.gauge_penalty`
CAB_GAUGE_WIDTH = 1e-3


def _signs_of(values) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if np.any(~np.isfinite(v)) or np.any(v == 0):
        raise ValueError(f"CAB stretches and curvature must be finite and non-zero, got {v}")
    return np.sign(v)


def _as_float_array(v) -> Array:
    return jnp.asarray(v, jnp.float64)


#: the tangential derivatives of lambda_tan that each CAB deflector fits
_TAN_DERIVATIVES = {
    "sis": (),
    "sie": ("dtan_lambda_tan",),
    "tan3": ("dtan_lambda_tan", "d2tan_lambda_tan", "d3tan_lambda_tan"),
}


class CABModel(AbstractSetup):
    """Four (``n_images``) :class:`~jaxcab.mass.curved_arc.CurvedArcSIE`, one per cutout, with
    theta0 at the point-source positions and ``alpha0_k = theta_k - quasar_source`` (see the
    module docstring), and one shared Sérsic + shapelets source.

    The signs of ``lambda_rad``, ``lambda_tan``, ``s_tan`` (arrays ``(n_images,)`` of +-1,
    fixed by the initial guess: the fit works on log |.|) and ``quasar_source`` (beta_q,
    arcsec, ``(2,)``) are arrays, traced: a fit of another lens with the same shapes reuses
    the compiled code. Static: ``n_max``, ``n_lens_light``, ``deflector``
    (:data:`~jaxcab.vocabulary.CAB_DEFLECTORS`: ``"sie"``, ``"sis"``: CurvedArcSIS,
    ``"tan3"``: :class:`~jaxcab.mass.curved_arc_tan3.CurvedArcTan3`). Build it with
    :func:`cab_model_from_lens` or :meth:`from_signs`.
    """

    sign_lambda_rad: Float[Array, " n"] = eqx.field(converter=_as_float_array)
    sign_lambda_tan: Float[Array, " n"] = eqx.field(converter=_as_float_array)
    sign_s_tan: Float[Array, " n"] = eqx.field(converter=_as_float_array)
    quasar_source: Float[Array, " 2"] = eqx.field(default=(0.0, 0.0),
                                                  converter=_as_float_array)
    n_max: int = eqx.field(static=True, default=5)
    n_lens_light: int = eqx.field(static=True, default=0)
    deflector: str = eqx.field(static=True, default="sie")
    satellite_light: bool = eqx.field(static=True, default=False)
    satellite_core: float = eqx.field(static=True, default=0.0)
    sersic_core: float = eqx.field(static=True, default=0.0)
    sky: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        check_core("CABModel.satellite", self.satellite_core)
        check_core("CABModel.sersic", self.sersic_core)
        if self.deflector not in CAB_DEFLECTORS:
            raise ValueError(f"CABModel.deflector must be one of {CAB_DEFLECTORS}, got "
                             f"{self.deflector!r}")
        _check_n_lens_light("CABModel", self.n_lens_light)
        check_n_max("CABModel", self.n_max)
        if self.quasar_source.shape != (2,):
            raise ValueError(f"CABModel.quasar_source must have shape (2,), got "
                             f"{self.quasar_source.shape}")
        for name in ("sign_lambda_rad", "sign_lambda_tan", "sign_s_tan"):
            v = np.asarray(getattr(self, name))
            if v.ndim != 1 or not np.all(np.abs(v) == 1.0):
                raise ValueError(f"CABModel.{name} must be 1-D and hold +1.0 / -1.0, got "
                                 f"{v.tolist()}")
        n = len(self.sign_lambda_rad)
        if n < 1 or len(self.sign_lambda_tan) != n or len(self.sign_s_tan) != n:
            raise ValueError("CABModel: one sign per image for lambda_rad, lambda_tan, s_tan")

    @classmethod
    def from_signs(cls, lambda_rad, lambda_tan, s_tan, quasar_source=(0.0, 0.0), n_max=5,
                   n_lens_light=0, deflector="sie"):
        """Model whose signs are those of the given (initial) values."""
        qs = np.asarray(quasar_source, dtype=float)
        return cls(_signs_of(lambda_rad), _signs_of(lambda_tan), _signs_of(s_tan), qs,
                   n_max, n_lens_light, deflector)

    def with_deflector(self, deflector: str, params: Params) -> tuple[CABModel, Params]:
        """This set-up with another CAB deflector (:data:`CAB_DEFLECTORS`) and ``params``
        adapted: the parameters the new deflector lacks are dropped (``"sis"``: the three
        tangential derivatives, ``"sie"``: ``d2tan_lambda_tan``, ``d3tan_lambda_tan``), those
        it adds are set to 0 if absent."""
        model = dataclasses.replace(self, deflector=deflector)
        params = dict(params)
        kept = _TAN_DERIVATIVES[deflector]
        for name in _TAN_DERIVATIVES["tan3"]:
            if name in kept:
                params.setdefault(name, jnp.zeros(self.n_images))
            else:
                params.pop(name, None)
        return model, params

    @property
    def n_images(self) -> int:
        return len(self.sign_lambda_rad)

    @property
    def space(self) -> ParameterSpace:
        n = self.n_images
        tr, shapes = _source_transforms(n)
        tr.update(lambda_rad=SignedLog(self.sign_lambda_rad),
                  lambda_tan=SignedLog(self.sign_lambda_tan), s_tan=SignedLog(self.sign_s_tan),
                  phi_tan=Identity())
        arc = ("lambda_rad", "lambda_tan", "s_tan", "phi_tan")
        for name in _TAN_DERIVATIVES[self.deflector]:
            tr[name] = Identity()
            arc = (*arc, name)
        for name in arc:
            shapes[name] = (n,)
        ll_tr, ll_shapes = _lens_light_transforms(self.n_lens_light)
        tr.update(ll_tr)
        shapes.update(ll_shapes)
        sat_tr, sat_shapes = _satellite_transforms(False, self.satellite_light)
        tr.update(sat_tr)
        shapes.update(sat_shapes)
        return ParameterSpace.create(tr, shapes)

    def gauge_residuals(self, u, u_ref):
        """The CAB likelihood and flux ratios are exactly flat along the source-plane scaling
        (all lambda x s, the source / s about ``quasar_source``;
        :func:`~jaxcab.fit.fisher.cab_scaling_direction`): this term pins the mean
        log|lambda_rad| at ``u_ref``'s (rms ``CAB_GAUGE_WIDTH``), so the optimiser and the
        sampler do not drift along it (unbounded, it let BFGS scale the lambdas by 0.03 and
        the source by 35 on high-SNR mocks); it does not change the flux ratios."""
        sl = self.space.slices()["lambda_rad"]
        return ((jnp.mean(u[sl]) - jnp.mean(u_ref[sl])) / CAB_GAUGE_WIDTH)[None]

    def lens(self, params: Params) -> PerCutout:
        x0, y0 = params["ps_x"], params["ps_y"]
        arc = (x0, y0, params["lambda_rad"], params["lambda_tan"], params["s_tan"],
               params["phi_tan"])
        shift = (x0 - self.quasar_source[0], y0 - self.quasar_source[1])
        if self.deflector == "sis":
            return PerCutout(CurvedArcSIS(*arc, *shift))
        if self.deflector == "tan3":
            tan = (params[name] for name in _TAN_DERIVATIVES["tan3"])
            return PerCutout(CurvedArcTan3(*arc, *tan, *shift))
        return PerCutout(CurvedArcSIE(*arc, params["dtan_lambda_tan"], *shift))

    def magnifications(self, params: Params) -> Float[Array, " n_images"]:
        """|mu_k| = |lambda_rad lambda_tan| of each cutout's model at theta0 (paper Eq.
        mag_CAB). With lens light one global lens light is evaluated in every cutout."""
        return cab_magnifications(params)


def cab_model_from_lens(lens, x_images, y_images, source: Params, *, n_max: int = 5,
                        center=(0.0, 0.0)) -> tuple[CABModel, Params]:
    """The CAB set-up initialised from any lens: the CAB quantities of ``lens`` at the image
    positions (the paper's advice: from a macromodel fit), ``quasar_source`` the mean source
    position of the images, and the source entries ``source`` (:func:`source_params`).
    ``center`` orients e_rad (see :func:`~jaxcab.lensing.curved_arc_quantities`)."""
    x = jnp.asarray(x_images, jnp.float64)
    y = jnp.asarray(y_images, jnp.float64)
    c = curved_arc_quantities(lens, x, y, center_x=center[0], center_y=center[1])
    bx, by = ray_shoot(lens, x, y)
    qs = np.array([float(jnp.mean(bx)), float(jnp.mean(by))])
    model = CABModel.from_signs(c.lambda_rad, c.lambda_tan, c.s_tan, qs, n_max)
    params = {"lambda_rad": c.lambda_rad, "lambda_tan": c.lambda_tan, "s_tan": c.s_tan,
              "phi_tan": c.phi_tan, "dtan_lambda_tan": c.dtan_lambda_tan,
              "ps_x": x, "ps_y": y, **source}
    return model, {k: jnp.asarray(v, jnp.float64) for k, v in params.items()}


def cab_magnifications(params: Params) -> jnp.ndarray:
    """|mu_k| = |lambda_rad lambda_tan| of each CAB model at its theta0 (paper Eq. mag_CAB)."""
    return jnp.abs(params["lambda_rad"] * params["lambda_tan"])
