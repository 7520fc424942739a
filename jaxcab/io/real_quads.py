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

from jaxcab.io.lenstronomy import (
    lens_from_lenstronomy,
    light_from_lenstronomy,
    observation_from_kwargs,
)
from jaxcab.light.base import LightProfile
from jaxcab.mass.base import LensProfile
from jaxcab.observation import Observation

#: which PSF variance map to use: samana's (masked beyond r > k/3 pixels, what the published
#: fits used), the full map, or none
VARIANCE_MAPS = ("samana", "full", "none")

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
