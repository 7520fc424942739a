"""Reader of the shared real-quad folders (HST F814W cutouts + JWST MIRI flux ratios).

Layout (one folder per lens, see that data set's README): ``<id>_hst.npz`` with the arrays
``image_data``, ``psf_kernel``, ``psf_variance_map`` (and ``..._samana_masked``),
``background_rms``, ``exposure_time``, ``transform_pix2angle``, ``ra_at_xy_0``,
``dec_at_xy_0``, ``x_image``, ``y_image``, ``image_position_sigma``, ``z_lens``,
``z_source``, ``measured_fluxes``, ``flux_ratios``, ``flux_ratio_cov``; and ``meta.json``
(the published model's start values, priors, lens light, checks). The arrays follow
lenstronomy's ``kwargs_data`` / ``kwargs_psf``, so the observation is
:func:`~jaxcab.io.lenstronomy.observation_from_kwargs` of them (RA grows to the left,
``T00 < 0``; the frame keeps ``T`` exactly).

Flux ratios: MIRI ``r_i = f_i / f_0`` (i = 1..3) in the order of ``x_image``, with their
covariance. :meth:`RealQuad.log_flux_ratios` gives jaxcab's ``F_ij = ln(f_i / f_j)`` in the
order ``[F01, F02, F03, F12, F13, F23]`` with the first-order (delta-method) covariance.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from jaxcab.fit.priors import GaussianPrior
from jaxcab.fit.setups import macro_params, source_params
from jaxcab.io.lenstronomy import (
    ellipticity_to_phi_q,
    lens_from_lenstronomy,
    light_from_lenstronomy,
    observation_from_kwargs,
)
from jaxcab.lensing import ray_shoot
from jaxcab.light.base import LightProfile
from jaxcab.mass.base import LensProfile
from jaxcab.mass.epl import EPL
from jaxcab.mass.shear import Shear
from jaxcab.mocks.lens_sampling import EPLShearParams, MockLensParams
from jaxcab.observation import Observation

#: which PSF variance map to use: samana's (masked beyond r > k/3 pixels, what the published
#: fits used), the full map, or none
VARIANCE_MAPS = ("samana", "full", "none")

#: samana's joint multipole prior (``OPTICAL_MULTIPOLE_PRIOR``: a3/a ~ N(0, 0.005),
#: a4/a ~ N(0, 0.01)); its ``_M1`` variant adds m = 1, whose width is not in the source read
#: here: N(0, 0.01) assumed, as a4's
MULTIPOLE_PRIORS = (("a1", 0.0, 0.01), ("a3", 0.0, 0.005), ("a4", 0.0, 0.01))

# F_ij = ln r_j ... as rows acting on (ln r1, ln r2, ln r3), F_ij = ln(f_i/f_j)
_PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))


@dataclasses.dataclass(frozen=True, eq=False)
class RealQuad:
    """One real quad: ``observation`` (an :class:`~jaxcab.observation.Observation`),
    ``flux_ratios`` (3,) MIRI ``f_i / f_0``, ``flux_ratio_cov`` (3, 3), ``measured_fluxes`` (4,)
    (normalised to image 0), ``image_position_sigma`` (4,) arcsec, ``start`` (the published
    model's start values, samana's flat dict: theta_E, gamma, e1, e2, centre, multipoles
    a{m}_a, delta_phi_m{m}, gamma1, gamma2, satellite_*), ``meta`` (all of meta.json)."""

    observation: Observation
    flux_ratios: np.ndarray
    flux_ratio_cov: np.ndarray
    measured_fluxes: np.ndarray
    image_position_sigma: np.ndarray
    start: dict[str, Any]
    meta: dict[str, Any]

    @property
    def name(self) -> str:
        return self.observation.name

    def log_flux_ratios(self) -> tuple[np.ndarray, np.ndarray]:
        """``(F, C)``: ``F_ij = ln(f_i / f_j)`` (6,) in jaxcab's order and its covariance
        (6, 6), to first order in the MIRI covariance."""
        r = np.asarray(self.flux_ratios, dtype=float)
        ln_f = np.concatenate([[0.0], np.log(r)])  # ln(f_i / f_0)
        jac = np.zeros((6, 4))
        for row, (i, j) in enumerate(_PAIRS):
            jac[row, i] += 1.0
            jac[row, j] -= 1.0
        jac = jac[:, 1:]  # ln f_0 / f_0 = 0 carries no error
        c_ln = self.flux_ratio_cov / np.outer(r, r)
        f = np.array([ln_f[i] - ln_f[j] for i, j in _PAIRS])
        return f, jac @ c_ln @ jac.T

    def start_lens(self, *, satellite: bool = True) -> LensProfile:
        """The published start macromodel as jaxcab profiles: EPL + Shear (+ the satellite
        SIS where there is one and ``satellite``). ``ValueError`` if its start multipoles
        are not zero (jaxcab has no EPL_MULTIPOLE_M1M3M4_ELL yet)."""
        s = self.start
        if any(float(s.get(f"a{m}_a", 0.0)) != 0.0 for m in (1, 3, 4)):
            raise ValueError("the start model has non-zero multipoles: not representable yet")
        names = ["EPL", "SHEAR"]
        kws = [{k: float(s[k]) for k in ("theta_E", "gamma", "e1", "e2", "center_x",
                                         "center_y")},
               {"gamma1": float(s["gamma1"]), "gamma2": float(s["gamma2"])}]
        if satellite and "satellite_SIS_theta_E" in s:
            names.append("SIS")
            kws.append({"theta_E": float(s["satellite_SIS_theta_E"]),
                        "center_x": float(s["satellite_x"]), "center_y": float(s["satellite_y"])})
        return lens_from_lenstronomy(names, kws)

    def _satellite_light_index(self) -> int | None:
        for sat in self.meta.get("satellites", []):
            for light_index, _lens_index, _keys in sat.get("tied_lens_light", []):
                return int(light_index)
        return None

    def lens_light_components(self) -> list[dict]:
        """The main deflector's published lens-light start values (not the satellite's) as
        ``fit_macromodel(lens_light=...)`` components (``R_sersic``, ``n_sersic``, ``q``,
        ``phi``, ``center_x``, ``center_y``)."""
        ll = self.meta["lens_light"]
        skip = self._satellite_light_index()
        out = []
        for k, kw in enumerate(ll["kwargs_init"]):
            if k == skip:
                continue
            phi, q = ellipticity_to_phi_q(kw.get("e1", 0.0), kw.get("e2", 0.0))
            out.append(dict(R_sersic=float(kw["R_sersic"]), n_sersic=float(kw["n_sersic"]),
                            q=q, phi=phi, center_x=float(kw["center_x"]),
                            center_y=float(kw["center_y"])))
        return out

    def satellite(self) -> dict | None:
        """The satellite's start (``fit_macromodel(satellite=...)``: its SIS theta_E and
        centre, and its tied light's R_sersic, n_sersic), or None without one."""
        s = self.start
        if "satellite_SIS_theta_E" not in s:
            return None
        out = {"theta_E": float(s["satellite_SIS_theta_E"]),
               "center_x": float(s["satellite_x"]), "center_y": float(s["satellite_y"])}
        k = self._satellite_light_index()
        if k is not None:
            kw = self.meta["lens_light"]["kwargs_init"][k]
            out.update(R_sersic=float(kw["R_sersic"]), n_sersic=float(kw["n_sersic"]))
        return out

    def priors(self, *, multipoles: bool = True) -> tuple[GaussianPrior, ...]:
        """The published run's macromodel priors (its launch script's
        ``kwargs_sample_macro_fixed``: ``GAUSSIAN`` on gamma and the satellite,
        ``TRUNC-HALF-GAUSS`` on q read as a Gaussian truncated to its bounds, the joint
        multipole prior :data:`MULTIPOLE_PRIORS` with ``multipoles``). samana draws them and
        holds them fixed per realisation; here they are priors of one fit."""
        spec = self.meta["samana_launch_script"]["kwargs_sample_macro_fixed"]
        names = {"gamma": "gamma", "q": "q", "satellite_1_theta_E": "satellite_theta_E",
                 "satellite_1_x": "satellite_x", "satellite_1_y": "satellite_y"}
        out = []
        for key, value in spec.items():
            if key.startswith("OPTICAL_MULTIPOLE_PRIOR"):
                if multipoles:
                    out.extend(GaussianPrior(*p) for p in MULTIPOLE_PRIORS)
                continue
            if key not in names:
                raise ValueError(f"{self.name}: prior {key!r} of the launch script is not "
                                 f"supported")
            kind, *args = value
            if kind == "GAUSSIAN":
                out.append(GaussianPrior(names[key], float(args[0]), float(args[1])))
            elif kind == "TRUNC-HALF-GAUSS":
                out.append(GaussianPrior(names[key], *(float(a) for a in args[:4])))
            else:
                raise ValueError(f"{self.name}: prior kind {kind!r} of {key!r} is not supported")
        return tuple(out)

    def start_params(self, *, multipoles: bool = True, R_sersic: float = 0.2) -> dict:
        """The ``fit_macromodel(init=...)`` dict of the published start macromodel (EPL +
        shear; multipoles at the set-up's small start amplitude), the measured image
        positions, and a generic source (Sérsic ``R_sersic`` arcsec, n = 1, q = 0.9, shapelet
        beta = R / 2) at the start lens's mean source position of the images (the published
        source start values are not used: J1251's is a copy of its lens light). Add the lens
        light and satellite with ``lens_light=`` / ``satellite=``."""
        lens = self.start_lens(satellite=True)
        parts = list(getattr(lens, "components", (lens,)))
        epl = next(p for p in parts if isinstance(p, EPL))
        shear = next(p for p in parts if isinstance(p, Shear))
        x = np.asarray(self.observation.x_images, dtype=float)
        y = np.asarray(self.observation.y_images, dtype=float)
        bx, by = ray_shoot(lens, x, y)
        lp = MockLensParams(EPLShearParams(
            float(epl.theta_E), float(epl.t), float(epl.q), float(epl.phi),
            float(shear.gamma), float(shear.phi), float(epl.center_x), float(epl.center_y)))
        src = source_params(R_sersic, 1.0, 0.9, 0.0, float(np.mean(bx)), float(np.mean(by)),
                            0.5 * R_sersic)
        return macro_params(lp, src, x, y, multipoles=multipoles)

    def start_lens_light(self) -> LightProfile:
        """The published lens-light start values (``SERSIC_ELLIPSE``; a circular ``SERSIC``
        as one with ``e1 = e2 = 0``) as jaxcab Sérsics (``b_n="approx"``)."""
        ll = self.meta["lens_light"]
        names, kws = [], []
        for name, kw in zip(ll["model_list"], ll["kwargs_init"], strict=True):
            if name == "SERSIC":
                name, kw = "SERSIC_ELLIPSE", {**kw, "e1": 0.0, "e2": 0.0}
            names.append(name)
            kws.append(kw)
        return light_from_lenstronomy(names, kws)


SHARED_LENSES = ("PSJ1606-2333", "J0405-3308", "J1251+2935", "J0259-1635")
"""The four systems of the project's shared ``data/real_quads`` folder."""


def find_real_quads(start: str | Path) -> Path | None:
    """The ``real_quads`` folder: ``$JAXCAB_REAL_QUADS`` if set, else the first
    ``shared/data/real_quads`` found in ``start`` or up to three folders above it; None if
    there is none."""
    env = os.environ.get("JAXCAB_REAL_QUADS")
    if env:
        return Path(env)
    for base in Path(start).resolve().parents[:4]:
        p = base / "shared" / "data" / "real_quads"
        if p.is_dir():
            return p
    return None


def _npz_path(folder: Path) -> Path:
    found = sorted(folder.glob("*_hst.npz"))
    if len(found) != 1:
        raise ValueError(f"{folder} must hold exactly one *_hst.npz file, found {len(found)}")
    return found[0]


def load_real_quad(
    path: str | Path,
    *,
    variance_map: str = "samana",
    cutout_size: int | None = None,
    supersampling: int = 1,
) -> RealQuad:
    """The :class:`RealQuad` of one lens folder ``path`` (holding ``*_hst.npz`` and
    ``meta.json``). ``variance_map``: one of :data:`VARIANCE_MAPS`. ``cutout_size`` (pixels,
    None: 2") and ``supersampling`` go to
    :func:`~jaxcab.io.lenstronomy.observation_from_kwargs`. ``ValueError`` for a missing
    file or key."""
    folder = Path(path)
    if not folder.is_dir():
        raise ValueError(f"{folder} is not a folder (expected one lens of real_quads/)")
    if variance_map not in VARIANCE_MAPS:
        raise ValueError(f"variance_map must be one of {VARIANCE_MAPS}, got {variance_map!r}")
    meta_path = folder / "meta.json"
    if not meta_path.is_file():
        raise ValueError(f"{folder} has no meta.json")
    meta = json.loads(meta_path.read_text())
    with np.load(_npz_path(folder), allow_pickle=False) as npz:
        d = {k: np.asarray(npz[k], dtype=float) for k in npz.files}
    need = ("image_data", "psf_kernel", "background_rms", "exposure_time",
            "transform_pix2angle", "ra_at_xy_0", "dec_at_xy_0", "x_image", "y_image",
            "z_lens", "z_source", "flux_ratios", "flux_ratio_cov", "measured_fluxes",
            "image_position_sigma")
    missing = [k for k in need if k not in d]
    if missing:
        raise ValueError(f"{folder}: npz is missing {missing}")
    kw_data = {k: d[k] for k in ("image_data", "transform_pix2angle")}
    kw_data.update({k: float(d[k]) for k in ("background_rms", "exposure_time", "ra_at_xy_0",
                                             "dec_at_xy_0")})
    kw_psf = {"psf_type": "PIXEL", "kernel_point_source": d["psf_kernel"],
              "point_source_supersampling_factor": 1}
    if variance_map != "none":
        key = "psf_variance_map_samana_masked" if variance_map == "samana" else "psf_variance_map"
        kw_psf["psf_variance_map"] = d[key]
    obs = observation_from_kwargs(
        kw_data, kw_psf, d["x_image"], d["y_image"], cutout_size=cutout_size,
        supersampling=supersampling, z_lens=float(d["z_lens"]), z_source=float(d["z_source"]),
        name=str(meta.get("lens", folder.name)),
    )
    return RealQuad(obs, d["flux_ratios"], d["flux_ratio_cov"], d["measured_fluxes"],
                    d["image_position_sigma"], dict(meta["samana_baseline_macromodel"]), meta)
