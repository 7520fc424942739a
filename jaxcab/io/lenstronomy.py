"""Conversion between lenstronomy keyword lists and jaxcab models (lenstronomy is never imported).

A lenstronomy model is a list of profile names and a list of keyword dicts, e.g.
``(["EPL", "SHEAR"], [{"theta_E": 1.0, "gamma": 2.0, ...}, {"gamma1": ..., ...}])``. The
functions here turn such lists into jaxcab profiles and back, by plain dict manipulation; the
output dicts hold every parameter of lenstronomy 1.14.2's ``param_names`` for that profile, as
Python floats (ints for ``m``, ``n_max``; a list of floats for shapelet ``amp``).

Conventions mapped (lenstronomy 1.14.2 -> jaxcab):

- ``EPL``: ``gamma = t + 1``; ``e1, e2`` <-> ``q, phi`` as lenstronomy's ``param_util``:
  ``phi = arctan2(e2, e1) / 2``, ``q = (1 - |e|) / (1 + |e|)``, ``e = (1 - q)/(1 + q) e^{2i phi}``.
  Position angles come back in (-pi/2, pi/2]; q = 1 comes back with phi = 0.
- ``SIE``, ``SIS``, ``NFW`` (``Rs`` -> ``R_s``): same parameters. An :class:`SIS` with a
  ``core`` is ``NIE`` with ``e1 = e2 = 0``, ``s_scale = core`` (an ``NIE`` with e != 0 has no
  jaxcab counterpart and raises).
- ``SHEAR``: ``gamma1 + i gamma2 = gamma e^{2 i phi}``; ``ra_0``, ``dec_0`` must be 0 (a shifted
  expansion point adds a constant deflection, which jaxcab's :class:`Shear` does not carry).
- ``CONVERGENCE``: ``kappa``; ``ra_0``, ``dec_0`` must be 0 for the same reason.
- ``MULTIPOLE_ELL``: ``a_m(lenstronomy) = a_m theta_E``, ``r_E = theta_E``; lenstronomy 1.14.2
  keeps the reference ellipse on the x axis, so only ``phi = 0`` maps exactly (and ``q = 1``,
  where the ellipse has no orientation: ``phi_m(lenstronomy) = phi_m + phi``). Exporting any
  other multipole raises unless ``approximate_multipoles=True``, which keeps ``q`` and the
  multipole's orientation on the sky (``phi_m + phi``) and drops the ellipse's rotation.
- ``CURVED_ARC_SIS_MST`` / ``CURVED_ARC_TAN_DIFF``: ``direction = phi_tan - sgn(s_tan) pi/2``,
  ``curvature = |s_tan|``, ``dtan_dtan = sgn(s_tan) dtan_lambda_tan / lambda_tan``,
  ``center = (x0, y0)``. Imports take ``s_tan = curvature > 0``, so an exported model with
  s_tan < 0 comes back as the identical model (phi_tan + pi, -s_tan, -dtan_lambda_tan). jaxcab's
  shift alpha0 has no counterpart in those profiles: a non-zero alpha0 is exported as a
  ``SHIFT`` entry (``alpha_x, alpha_y``, lenstronomy's ``constant_shift.Shift``) right after the
  arc, and on import a ``SHIFT`` right after a curved arc is folded back into its alpha0. A
  ``SHIFT`` anywhere else raises (jaxcab has no stand-alone constant deflection).
  ``CURVED_ARC_TAN_DIFF`` maps exactly when dtan_dtan = 0 or 1/lambda_tan <= 1/lambda_rad
  (always true for quantities measured on a lens); otherwise lenstronomy orients its SIE
  differently (see :mod:`jaxcab.mass.curved_arc`) and the conversion raises.
- Light ``SERSIC_ELLIPSE``: jaxcab's :class:`Sersic` with ``b_n="approx"`` is lenstronomy's
  profile exactly. Imports give ``b_n="approx"``; exporting a ``b_n="exact"`` Sersic raises (its
  b_n, hence its shape at a given R_sersic, differs from lenstronomy's by up to 0.02), and so
  does one with a ``core`` (lenstronomy has no soft-cored Sérsic).
- Light ``SHAPELETS``: ``amp`` (lenstronomy's order) <-> ``coefficients``, ``n_max``, ``beta``.

Data: :func:`observation_from_kwargs` turns lenstronomy's ``kwargs_data`` / ``kwargs_psf``
(and the quasar image positions) into an :class:`~jaxcab.observation.Observation` on the
same pixels: any ``transform_pix2angle`` (flipped, rotated) is kept exactly by the frame's
affine pix -> sky map (:meth:`~jaxcab.imaging.grid.PixelGrid.from_transform`), nothing is
resampled, and the model is evaluated at the true sky positions of the (sub-)pixels.

Several entries give a :class:`~jaxcab.mass.base.CompositeLens` (or
:class:`~jaxcab.light.base.CompositeLight`); one entry gives the bare profile. Exports accept
composites, :class:`~jaxcab.mass.base.StackedLens` (one entry per stacked profile) and bare
profiles with scalar parameters.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np

from jaxcab.imaging.cutouts import Cutout, make_cutouts
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel
from jaxcab.imaging.pixel_psf import PixelPSF
from jaxcab.imaging.psf import GaussianPSF
from jaxcab.light.base import CompositeLight, LightProfile
from jaxcab.light.sersic import Sersic
from jaxcab.light.shapelets import Shapelets
from jaxcab.light.uniform import Uniform
from jaxcab.mass.base import CompositeLens, LensProfile, StackedLens
from jaxcab.mass.curved_arc import CurvedArcSIE, CurvedArcSIS
from jaxcab.mass.curved_arc_tan3 import CurvedArcTan3
from jaxcab.mass.epl import EPL
from jaxcab.mass.multipoles import EllipticalMultipole
from jaxcab.mass.nfw import NFW
from jaxcab.mass.shear import Shear
from jaxcab.mass.sheet import ConvergenceSheet
from jaxcab.mass.sie import SIE
from jaxcab.mass.sis import SIS
from jaxcab.observation import Observation

SUPPORTED_LENS_PROFILES = (
    "EPL",
    "SIE",
    "SIS",
    "NIE",
    "SHEAR",
    "CONVERGENCE",
    "MULTIPOLE_ELL",
    "NFW",
    "CURVED_ARC_SIS_MST",
    "CURVED_ARC_TAN_DIFF",
    "SHIFT",
)
SUPPORTED_LIGHT_PROFILES = ("SERSIC_ELLIPSE", "SHAPELETS", "UNIFORM")

_HALF_PI = 0.5 * np.pi


# --------------------------------------------------------------------------- param_util
def ellipticity_to_phi_q(e1: float, e2: float) -> tuple[float, float]:
    """(phi, q) of lenstronomy's ellipticity (e1, e2): phi = arctan2(e2, e1)/2 in
    (-pi/2, pi/2], q = (1 - |e|)/(1 + |e|) (|e| capped at 0.9999, as lenstronomy)."""
    c = min(float(np.hypot(e1, e2)), 0.9999)
    return float(np.arctan2(e2, e1) / 2.0), (1.0 - c) / (1.0 + c)


def phi_q_to_ellipticity(phi: float, q: float) -> tuple[float, float]:
    """lenstronomy's (e1, e2) = (1 - q)/(1 + q) (cos 2phi, sin 2phi)."""
    c = (1.0 - q) / (1.0 + q)
    return c * float(np.cos(2.0 * phi)), c * float(np.sin(2.0 * phi))


# ------------------------------------------------------------------------------ helpers
def _f(value) -> float:
    arr = np.asarray(value, dtype=float)
    if arr.shape != ():
        raise ValueError(
            f"only profiles with scalar parameters can be exported, got shape {arr.shape} "
            "(wrap batched profiles in a StackedLens)"
        )
    return float(arr)


def _get(kw: dict, name: str, profile: str, default=None) -> float:
    if name in kw:
        return kw[name]
    if default is None:
        raise ValueError(f"lenstronomy {profile} keyword dict is missing {name!r}, got {kw!r}")
    return default


def _check_keys(kw: dict, allowed: Sequence[str], profile: str) -> None:
    extra = sorted(set(kw) - set(allowed))
    if extra:
        raise ValueError(
            f"unknown keyword(s) {extra} for lenstronomy {profile}; expected {list(allowed)}"
        )


def _zero_offset(kw: dict, profile: str, what: str) -> None:
    ra0, dec0 = float(kw.get("ra_0", 0.0)), float(kw.get("dec_0", 0.0))
    if ra0 != 0.0 or dec0 != 0.0:
        raise ValueError(
            f"lenstronomy {profile} with ra_0={ra0}, dec_0={dec0} != 0 is not supported: the "
            f"shifted expansion point adds a constant deflection, and jaxcab's {what} is "
            "expanded around the origin"
        )


def _unknown(name, supported) -> ValueError:
    return ValueError(f"unsupported lenstronomy profile {name!r}; supported: {list(supported)}")


# --------------------------------------------------------------------------------- lens
_LENS_KEYS = {
    "EPL": ("theta_E", "gamma", "e1", "e2", "center_x", "center_y"),
    "SIE": ("theta_E", "e1", "e2", "center_x", "center_y"),
    "SIS": ("theta_E", "center_x", "center_y"),
    "NIE": ("theta_E", "e1", "e2", "s_scale", "center_x", "center_y"),
    "SHEAR": ("gamma1", "gamma2", "ra_0", "dec_0"),
    "CONVERGENCE": ("kappa", "ra_0", "dec_0"),
    "MULTIPOLE_ELL": ("m", "a_m", "phi_m", "q", "center_x", "center_y", "r_E"),
    "NFW": ("Rs", "alpha_Rs", "center_x", "center_y"),
    "CURVED_ARC_SIS_MST": (
        "tangential_stretch",
        "radial_stretch",
        "curvature",
        "direction",
        "center_x",
        "center_y",
    ),
    "CURVED_ARC_TAN_DIFF": (
        "tangential_stretch",
        "radial_stretch",
        "curvature",
        "dtan_dtan",
        "direction",
        "center_x",
        "center_y",
    ),
    "SHIFT": ("alpha_x", "alpha_y"),
}


def _check_tan_diff_orientation(lambda_rad, lambda_tan, dtan) -> None:
    if dtan != 0.0 and 1.0 / lambda_tan > 1.0 / lambda_rad:
        raise ValueError(
            "CURVED_ARC_TAN_DIFF with 1/tangential_stretch > 1/radial_stretch "
            f"(lambda_tan={lambda_tan}, lambda_rad={lambda_rad}) and dtan_dtan != 0 has no exact "
            "jaxcab counterpart: lenstronomy orients its SIE by the sign of dtan_dtan alone "
            "(see jaxcab.mass.curved_arc)"
        )


def _lens_entry(name: str, kw: dict) -> LensProfile:
    if name not in _LENS_KEYS:
        raise _unknown(name, SUPPORTED_LENS_PROFILES)
    _check_keys(kw, _LENS_KEYS[name], name)
    g = lambda key, default=None: _get(kw, key, name, default)  # noqa: E731
    centre = (g("center_x", 0.0), g("center_y", 0.0))
    if name in ("EPL", "SIE"):
        phi, q = ellipticity_to_phi_q(g("e1"), g("e2"))
        if name == "SIE":
            return SIE(g("theta_E"), q, phi, *centre)
        return EPL(g("theta_E"), g("gamma") - 1.0, q, phi, *centre)
    if name == "SIS":
        return SIS(g("theta_E"), *centre)
    if name == "NIE":
        if g("e1") != 0.0 or g("e2") != 0.0:
            raise ValueError(f"NIE with e1, e2 = {g('e1')}, {g('e2')}: only the round NIE (a "
                             "cored SIS, e1 = e2 = 0) has a jaxcab counterpart")
        return SIS(g("theta_E"), *centre, core=g("s_scale"))
    if name == "SHEAR":
        _zero_offset(kw, name, "Shear")
        g1, g2 = g("gamma1"), g("gamma2")
        return Shear(float(np.hypot(g1, g2)), float(np.arctan2(g2, g1) / 2.0))
    if name == "CONVERGENCE":
        _zero_offset(kw, name, "ConvergenceSheet")
        return ConvergenceSheet(g("kappa"))
    if name == "MULTIPOLE_ELL":
        r_e = g("r_E", 1.0)
        m = kw["m"] if "m" in kw else g("m")
        if isinstance(m, float) and m.is_integer():
            m = int(m)
        return EllipticalMultipole(m, g("a_m") / r_e, g("phi_m"), g("q"), 0.0, r_e, *centre)
    if name == "NFW":
        return NFW(g("Rs"), g("alpha_Rs"), *centre)
    if name == "SHIFT":
        raise ValueError(
            "a lenstronomy SHIFT entry is only supported right after a CURVED_ARC_SIS_MST or "
            "CURVED_ARC_TAN_DIFF entry (it becomes that arc's alpha0): jaxcab has no "
            "stand-alone constant deflection"
        )
    # curved arcs: s_tan = curvature > 0
    lam_t, lam_r, curv = g("tangential_stretch"), g("radial_stretch"), g("curvature")
    if not curv > 0:
        raise ValueError(f"lenstronomy {name} needs curvature > 0, got {curv!r}")
    phi_tan = g("direction") + _HALF_PI
    if name == "CURVED_ARC_SIS_MST":
        return CurvedArcSIS(centre[0], centre[1], lam_r, lam_t, curv, phi_tan)
    dtan = g("dtan_dtan")
    _check_tan_diff_orientation(lam_r, lam_t, dtan)
    return CurvedArcSIE(centre[0], centre[1], lam_r, lam_t, curv, phi_tan, dtan * lam_t)


def lens_from_lenstronomy(
    lens_model_list: Sequence[str], kwargs_lens: Sequence[dict]
) -> LensProfile:
    """The jaxcab lens of a lenstronomy (``lens_model_list``, ``kwargs_lens``) pair.

    One entry gives the bare profile, several a :class:`CompositeLens` in list order (a
    ``SHIFT`` entry right after a curved arc is folded into that arc's alpha0). Raises
    ``ValueError`` for unsupported profile names (listing :data:`SUPPORTED_LENS_PROFILES`),
    unknown or missing keywords, and parameters without an exact jaxcab counterpart (see the
    module docstring).
    """
    names, kwargs = list(lens_model_list), list(kwargs_lens)
    if len(names) != len(kwargs):
        raise ValueError(
            f"lens_model_list has {len(names)} entries but kwargs_lens has {len(kwargs)}"
        )
    if not names:
        raise ValueError("lens_model_list is empty")
    out: list[LensProfile] = []
    for i, (name, kw) in enumerate(zip(names, kwargs, strict=True)):
        if name == "SHIFT" and i > 0 and names[i - 1].startswith("CURVED_ARC_"):
            _check_keys(kw, _LENS_KEYS["SHIFT"], "SHIFT")
            arc = out[-1]
            if (float(arc.alpha0_x), float(arc.alpha0_y)) != (0.0, 0.0):
                raise ValueError("only one SHIFT entry may follow a curved arc")
            ax, ay = _get(kw, "alpha_x", "SHIFT"), _get(kw, "alpha_y", "SHIFT")
            fields = {k: getattr(arc, k) for k in arc.__dataclass_fields__}
            out[-1] = type(arc)(**{**fields, "alpha0_x": ax, "alpha0_y": ay})
            continue
        out.append(_lens_entry(name, dict(kw)))
    return out[0] if len(out) == 1 else CompositeLens(tuple(out))


def _flatten_lens(lens: LensProfile) -> list[LensProfile]:
    if isinstance(lens, CompositeLens):
        return [p for c in lens.components for p in _flatten_lens(c)]
    if isinstance(lens, StackedLens):
        n = np.shape(jax.tree.leaves(lens.profiles)[0])[0]
        return [jax.tree.map(lambda leaf, i=i: leaf[i], lens.profiles) for i in range(n)]
    return [lens]


def _multipole_entry(p: EllipticalMultipole, approximate: bool) -> dict:
    phi, q, phi_m = _f(p.phi), _f(p.q), _f(p.phi_m)
    if phi != 0.0:
        if q != 1.0 and not approximate:
            raise ValueError(
                f"EllipticalMultipole with phi={phi} != 0 (and q={q} < 1) has no exact "
                "lenstronomy 1.14.2 MULTIPOLE_ELL counterpart (its reference ellipse is on the "
                "x axis); pass approximate_multipoles=True to export it with the ellipse "
                "unrotated and phi_m + phi as the multipole's orientation"
            )
        phi_m = phi_m + phi
    t = _f(p.theta_E)
    return dict(
        m=int(p.m),
        a_m=_f(p.a_m) * t,
        phi_m=phi_m,
        q=q,
        center_x=_f(p.center_x),
        center_y=_f(p.center_y),
        r_E=t,
    )


def _arc_entries(p: CurvedArcSIS | CurvedArcSIE) -> list[tuple[str, dict]]:
    lam_r, lam_t, s = _f(p.lambda_rad), _f(p.lambda_tan), _f(p.s_tan)
    sign = 1.0 if s > 0 else -1.0
    kw = dict(
        tangential_stretch=lam_t,
        radial_stretch=lam_r,
        curvature=abs(s),
        direction=_f(p.phi_tan) - sign * _HALF_PI,
        center_x=_f(p.x0),
        center_y=_f(p.y0),
    )
    if isinstance(p, CurvedArcSIE):
        dtan = sign * _f(p.dtan_lambda_tan) / lam_t
        _check_tan_diff_orientation(lam_r, lam_t, dtan)
        name, kw = "CURVED_ARC_TAN_DIFF", {**kw, "dtan_dtan": dtan}
        kw = {k: kw[k] for k in _LENS_KEYS[name]}
    else:
        name = "CURVED_ARC_SIS_MST"
    out = [(name, kw)]
    ax, ay = _f(p.alpha0_x), _f(p.alpha0_y)
    if ax != 0.0 or ay != 0.0:
        out.append(("SHIFT", dict(alpha_x=ax, alpha_y=ay)))
    return out


def _lens_to_entries(p: LensProfile, approximate_multipoles: bool) -> list[tuple[str, dict]]:
    if isinstance(p, EPL | SIE):
        e1, e2 = phi_q_to_ellipticity(_f(p.phi), _f(p.q))
        kw = dict(
            theta_E=_f(p.theta_E), e1=e1, e2=e2, center_x=_f(p.center_x), center_y=_f(p.center_y)
        )
        if isinstance(p, SIE):
            return [("SIE", kw)]
        kw["gamma"] = _f(p.t) + 1.0
        return [("EPL", {k: kw[k] for k in _LENS_KEYS["EPL"]})]
    if isinstance(p, SIS):
        kw = dict(theta_E=_f(p.theta_E), center_x=_f(p.center_x), center_y=_f(p.center_y))
        if p.core:
            return [("NIE", dict(kw, e1=0.0, e2=0.0, s_scale=float(p.core)))]
        return [("SIS", kw)]
    if isinstance(p, Shear):
        g, phi = _f(p.gamma), _f(p.phi)
        return [
            (
                "SHEAR",
                dict(
                    gamma1=g * float(np.cos(2 * phi)),
                    gamma2=g * float(np.sin(2 * phi)),
                    ra_0=0.0,
                    dec_0=0.0,
                ),
            )
        ]
    if isinstance(p, ConvergenceSheet):
        return [("CONVERGENCE", dict(kappa=_f(p.kappa), ra_0=0.0, dec_0=0.0))]
    if isinstance(p, EllipticalMultipole):
        return [("MULTIPOLE_ELL", _multipole_entry(p, approximate_multipoles))]
    if isinstance(p, NFW):
        return [
            (
                "NFW",
                dict(
                    Rs=_f(p.R_s),
                    alpha_Rs=_f(p.alpha_Rs),
                    center_x=_f(p.center_x),
                    center_y=_f(p.center_y),
                ),
            )
        ]
    if isinstance(p, CurvedArcSIS | CurvedArcSIE):
        return _arc_entries(p)
    if isinstance(p, CurvedArcTan3):
        raise ValueError("CurvedArcTan3 has no lenstronomy profile (lenstronomy's curved arcs "
                         "have no 2nd or 3rd tangential derivative of lambda_tan)")
    raise ValueError(
        f"cannot export {type(p).__name__} to lenstronomy; supported jaxcab lenses: EPL, SIE, "
        "SIS, Shear, ConvergenceSheet, EllipticalMultipole, NFW, CurvedArcSIS, CurvedArcSIE "
        "(and CompositeLens/StackedLens of them)"
    )


def lens_to_lenstronomy(
    lens: LensProfile, *, approximate_multipoles: bool = False
) -> tuple[list[str], list[dict]]:
    """(``lens_model_list``, ``kwargs_lens``) of a jaxcab lens, for lenstronomy 1.14.2.

    Composites and stacks are flattened in order. ``approximate_multipoles``: export
    multipoles with a rotated (phi != 0, q < 1) reference ellipse approximately (see the module
    docstring) instead of raising.
    """
    names, kwargs = [], []
    for p in _flatten_lens(lens):
        for name, kw in _lens_to_entries(p, approximate_multipoles):
            names.append(name)
            kwargs.append(kw)
    return names, kwargs


# -------------------------------------------------------------------------------- light
_LIGHT_KEYS = {
    "SERSIC_ELLIPSE": ("amp", "R_sersic", "n_sersic", "e1", "e2", "center_x", "center_y"),
    "SHAPELETS": ("amp", "n_max", "beta", "center_x", "center_y"),
    "UNIFORM": ("amp",),
}


def _light_entry(name: str, kw: dict) -> LightProfile:
    if name not in _LIGHT_KEYS:
        raise _unknown(name, SUPPORTED_LIGHT_PROFILES)
    _check_keys(kw, _LIGHT_KEYS[name], name)
    g = lambda key, default=None: _get(kw, key, name, default)  # noqa: E731
    if name == "UNIFORM":
        return Uniform(g("amp"))
    centre = (g("center_x", 0.0), g("center_y", 0.0))
    if name == "SERSIC_ELLIPSE":
        phi, q = ellipticity_to_phi_q(g("e1"), g("e2"))
        return Sersic(g("amp"), g("R_sersic"), g("n_sersic"), q, phi, *centre, b_n="approx")
    n_max = g("n_max")
    if isinstance(n_max, float) and n_max.is_integer():
        n_max = int(n_max)
    amp = np.asarray(g("amp"), dtype=float)
    return Shapelets(n_max, g("beta"), *centre, coefficients=amp)


def light_from_lenstronomy(
    light_model_list: Sequence[str], kwargs_light: Sequence[dict]
) -> LightProfile:
    """The jaxcab light profile of a lenstronomy (``light_model_list``, ``kwargs_light``) pair.

    One entry gives the bare profile, several a :class:`CompositeLight`. ``SERSIC_ELLIPSE``
    becomes a ``Sersic(..., b_n="approx")`` (lenstronomy's b_n). Raises ``ValueError`` for
    unsupported names (listing :data:`SUPPORTED_LIGHT_PROFILES`) and bad keywords.
    """
    names, kwargs = list(light_model_list), list(kwargs_light)
    if len(names) != len(kwargs):
        raise ValueError(
            f"light_model_list has {len(names)} entries but kwargs_light has {len(kwargs)}"
        )
    if not names:
        raise ValueError("light_model_list is empty")
    out = [_light_entry(n, dict(kw)) for n, kw in zip(names, kwargs, strict=True)]
    return out[0] if len(out) == 1 else CompositeLight(tuple(out))


def _light_to_entry(p: LightProfile) -> tuple[str, dict]:
    if isinstance(p, Sersic):
        if p.b_n != "approx":
            raise ValueError(
                "Sersic with b_n='exact' has no exact lenstronomy counterpart (SERSIC_ELLIPSE "
                "uses b_n = 1.9992 n - 0.3271, up to 0.02 off the exact root); build it with "
                "b_n='approx' to export it"
            )
        if p.core:
            raise ValueError(f"Sersic with core={p.core} has no lenstronomy counterpart "
                             "(SERSIC_ELLIPSE has no soft core)")
        e1, e2 = phi_q_to_ellipticity(_f(p.phi), _f(p.q))
        return "SERSIC_ELLIPSE", dict(
            amp=_f(p.amp),
            R_sersic=_f(p.R_sersic),
            n_sersic=_f(p.n_sersic),
            e1=e1,
            e2=e2,
            center_x=_f(p.center_x),
            center_y=_f(p.center_y),
        )
    if isinstance(p, Uniform):
        return "UNIFORM", dict(amp=_f(p.amp))
    if isinstance(p, Shapelets):
        if p.coefficients is None:
            raise ValueError("Shapelets.coefficients is None: set them before exporting")
        return "SHAPELETS", dict(
            amp=[float(a) for a in np.asarray(p.coefficients, dtype=float)],
            n_max=int(p.n_max),
            beta=_f(p.beta),
            center_x=_f(p.center_x),
            center_y=_f(p.center_y),
        )
    raise ValueError(
        f"cannot export {type(p).__name__} to lenstronomy; supported jaxcab light profiles: "
        "Sersic (b_n='approx'), Shapelets (and CompositeLight of them)"
    )


def _flatten_light(light: LightProfile) -> list[LightProfile]:
    if isinstance(light, CompositeLight):
        return [p for c in light.components for p in _flatten_light(c)]
    return [light]


def light_to_lenstronomy(light: LightProfile) -> tuple[list[str], list[dict]]:
    """(``light_model_list``, ``kwargs_light``) of a jaxcab light profile (composites flattened)."""
    entries = [_light_to_entry(p) for p in _flatten_light(light)]
    return [n for n, _ in entries], [kw for _, kw in entries]


# --------------------------------------------------------------------------------- data
_DATA_REQUIRED = ("image_data", "background_rms", "exposure_time", "transform_pix2angle",
                  "ra_at_xy_0", "dec_at_xy_0")
_DATA_OPTIONAL = ("noise_map",)
_PSF_KEYS = {
    "GAUSSIAN": ("psf_type", "fwhm", "truncation", "pixel_size"),
    "PIXEL": ("psf_type", "kernel_point_source", "psf_variance_map",
              "point_source_supersampling_factor", "kernel_point_source_normalisation",
              "kernel_point_source_init", "pixel_size"),
}
#: cutout side when none is given (arcsec), as the paper's 40 pixels of 0.05"
DEFAULT_CUTOUT_ARCSEC = 2.0


def _scalar(kw: dict, key: str, what: str) -> float:
    v = np.asarray(kw[key], dtype=float)
    if v.shape != () or not (np.isfinite(v) and v > 0):
        raise ValueError(f"{what}[{key!r}] must be one finite number > 0, got {kw[key]!r}")
    return float(v)


def _match_size(vm: np.ndarray, n: int) -> np.ndarray:
    """lenstronomy's ``kernel_util.match_kernel_size``: cut or zero-pad a square map to n."""
    m = len(vm)
    if m == n:
        return vm
    if m > n:
        a = (m - n) // 2
        return vm[a:a + n, a:a + n]
    out = np.zeros((n, n))
    a = (n - m) // 2
    out[a:a + m, a:a + m] = vm
    return out


def psf_from_kwargs(kwargs_psf: dict) -> GaussianPSF | PixelPSF:
    """The jaxcab PSF of lenstronomy's ``kwargs_psf``: ``"GAUSSIAN"`` (``fwhm`` arcsec,
    ``truncation``) or ``"PIXEL"`` (``kernel_point_source``, odd, normalised;
    ``point_source_supersampling_factor``; ``psf_variance_map`` matched to the pixel kernel's
    size and divided by the kernel's input sum², as lenstronomy 1.14.2's ``PSF``).
    ``ValueError`` for other types, unknown or missing keys, an even or bad kernel."""
    kw = dict(kwargs_psf)
    kind = kw.get("psf_type")
    if kind not in _PSF_KEYS:
        raise ValueError(f"kwargs_psf['psf_type'] must be 'PIXEL' or 'GAUSSIAN', got {kind!r}")
    _check_keys(kw, _PSF_KEYS[kind], f"kwargs_psf ({kind})")
    if kind == "GAUSSIAN":
        if "fwhm" not in kw:
            raise ValueError("kwargs_psf (GAUSSIAN) is missing 'fwhm' (arcsec)")
        return GaussianPSF.from_fwhm(_scalar(kw, "fwhm", "kwargs_psf"),
                                     float(kw.get("truncation", 5.0)))
    if "kernel_point_source" not in kw:
        raise ValueError("kwargs_psf (PIXEL) is missing 'kernel_point_source'")
    if not kw.get("kernel_point_source_normalisation", True):
        raise ValueError("kernel_point_source_normalisation=False is not supported "
                         "(jaxcab normalises the kernel to unit sum)")
    kernel = np.asarray(kw["kernel_point_source"], dtype=float)
    if kernel.ndim != 2 or kernel.shape[0] % 2 == 0 or kernel.shape[1] % 2 == 0:
        raise ValueError(f"kwargs_psf['kernel_point_source'] must be a 2-D kernel of odd "
                         f"sizes (centred on its middle pixel), got shape {kernel.shape}")
    s = kw.get("point_source_supersampling_factor", 1)
    psf = PixelPSF(kernel, s)
    vm = kw.get("psf_variance_map")
    if vm is None:
        return psf
    vm = np.asarray(vm, dtype=float)
    if vm.ndim != 2 or vm.shape[0] != vm.shape[1] or vm.shape[0] % 2 == 0:
        raise ValueError(f"kwargs_psf['psf_variance_map'] must be square of odd size, got "
                         f"shape {vm.shape}")
    n = psf.pixel_kernel.shape[0]
    vm = _match_size(vm, n) / float(kernel.sum()) ** 2
    return PixelPSF(kernel, s, vm)


def observation_from_kwargs(
    kwargs_data: dict,
    kwargs_psf: dict,
    x_images,
    y_images,
    *,
    cutout_size: int | None = None,
    cutouts: Sequence[Cutout] | None = None,
    min_cutout_size: int = 10,
    supersampling: int = 1,
    z_lens: float | None = None,
    z_source: float | None = None,
    name: str = "",
):
    """An :class:`~jaxcab.observation.Observation` of lenstronomy-style data.

    ``kwargs_data``: ``image_data`` (ny, nx) counts/s, ``background_rms`` (counts/s),
    ``exposure_time`` (s, one number), ``transform_pix2angle`` (2, 2) and ``ra_at_xy_0``,
    ``dec_at_xy_0`` (arcsec; ``(ra, dec) = T @ (col, row) + (ra0, dec0)``), optional
    ``noise_map`` (rms, replaces the model-based variance as in lenstronomy).
    ``kwargs_psf``: see :func:`psf_from_kwargs`. ``x_images``, ``y_images`` (4,): the quasar
    images (arcsec, the same ra/dec frame). Cutouts: ``cutouts`` as given, or
    :func:`~jaxcab.imaging.cutouts.make_cutouts` of side ``cutout_size`` pixels (None: 2" in
    this image's pixels) down to ``min_cutout_size``. ``supersampling``: of the extended
    light (lenstronomy's ``supersampling_factor``). ``ValueError`` naming the problem for a
    missing or unknown key, a non-finite pixel, an even kernel, an image off the frame,
    overlapping cutouts.
    """
    kw = dict(kwargs_data)
    for key in _DATA_REQUIRED:
        if key not in kw or kw[key] is None:
            raise ValueError(f"kwargs_data is missing {key!r} (needed: {list(_DATA_REQUIRED)})")
    _check_keys(kw, _DATA_REQUIRED + _DATA_OPTIONAL, "kwargs_data")
    data = np.asarray(kw["image_data"], dtype=float)
    if data.ndim != 2:
        raise ValueError(f"kwargs_data['image_data'] must be 2-D, got shape {data.shape}")
    bad = int(np.sum(~np.isfinite(data)))
    if bad:
        raise ValueError(f"kwargs_data['image_data'] has {bad} NaN/inf pixels")
    ny, nx = data.shape
    frame = PixelGrid.from_transform(nx, ny, kw["transform_pix2angle"], kw["ra_at_xy_0"],
                                     kw["dec_at_xy_0"])
    noise = NoiseModel(_scalar(kw, "background_rms", "kwargs_data"),
                       _scalar(kw, "exposure_time", "kwargs_data"))
    psf = psf_from_kwargs(kwargs_psf)
    if cutouts is None:
        size = (int(round(DEFAULT_CUTOUT_ARCSEC / frame.pixel_scale)) if cutout_size is None
                else cutout_size)
        cutouts = make_cutouts(frame, x_images, y_images, size=size,
                               min_size=min(min_cutout_size, size))
    meta = {"transform_pix2angle": frame.transform_pix2angle.tolist(),
            "ra_at_xy_0": float(kw["ra_at_xy_0"]), "dec_at_xy_0": float(kw["dec_at_xy_0"])}
    return Observation(
        data=data, frame=frame, psf=psf, noise=noise, x_images=x_images, y_images=y_images,
        cutouts=tuple(cutouts), supersampling=supersampling, noise_map=kw.get("noise_map"),
        z_lens=z_lens, z_source=z_source, name=name, metadata=meta,
    )
