"""The subhalo of case (iii) (§3.1.1): one NFW halo in the lens plane near a quasar image.

- mass: M200 log-uniform in [1e7, 1e9] M_sun (M200 with respect to 200 rho_crit(z_lens));
- concentration: the Diemer & Joyce (2019) median c200c(M200, z) from colossus, with 0.2 dex
  log-normal scatter, log10 c200 = log10 c_DJ19 + N(0, 0.2);
- position: uniform in a disk of radius theta_10 around the chosen image (see :func:`theta_10`).

Cosmology. jaxcab converts (M200, c200) to angles with astropy's ``Planck18``
(:meth:`jaxcab.mass.nfw.NFW.from_m200`); the c-M relation uses colossus' ``planck18``
(H0 = 67.66, Om0 = 0.3111, Ob0 = 0.049, sigma8 = 0.8102, ns = 0.9665), the same Planck 2018
parameters: its Om0 is astropy's Om0 + Onu0 (0.30966 + 0.00144, colossus has no massive
neutrinos) and the two rho_crit(0.6) agree to 1e-4. colossus takes masses in M_sun / h; the
conversion is done here (``M [M_sun / h] = M [M_sun] * h``). colossus keeps a global
"current" cosmology: it is set to ``planck18`` for each call and restored afterwards.

theta_10, the definition used here. The paper defines theta_10 by
``| log|mu_NFW(||theta|| = theta_10)| - 1 | = 0.1``, "the radius at which the additional
magnification from the NFW profile is ~10%, such that the subhalo would produce a significant
flux-ratio anomaly (>~10%)". Read literally (the halo's own magnification, without the main
lens) this radius is below the image-plane size of the 5 pc quasar source for most of the
mass range (measured for c200 = 13: 6e-6" at 1e7 M_sun, 1.2e-3" at 1e8, 0.023" at 1e9; the
source's FWHM is 0.6 mas at z = 1.9, a few mas once stretched by the macro lens), so it does
not deliver the anomaly it is meant for. The
default here is the anomaly itself: with the macro lens's Hessian H_macro at the image
theta_img and the halo placed at distance d in direction psi,

    Delta M(d, psi) = ln|det A_macro(theta_img)| - ln|det(A_macro(theta_img) - H_NFW(theta_img))|

is the change of the image's log-magnification M = ln|mu| (point source, image position held
fixed: the halo's astrometric shift is neglected, as in the paper). theta_10 is the largest
d at which ``min_psi |Delta M(d, psi)| = threshold`` (0.1), the minimum over ``n_directions``
(16) equally spaced psi: a halo placed closer than theta_10, in any direction, changes the
image's point-source flux by at least ~10% (|Delta M| >= 0.1, i.e. a factor e^0.1), given
that |Delta M| decreases outwards along each direction (it does for the NFW in the macro
lenses tested). Measured for c200 = 13 around the four images of one Table tab:mock_params
lens (|mu| = 7-11): theta_10 = 0.6-4.5 mas at 1e7 M_sun, 8-26 mas at 1e8, 41-105 mas at 1e9.
For the lightest halos that is comparable with the magnified 5 pc source, so the
finite-source anomaly can stay below the point-source 10%. With ``lens=None`` the same rule
is applied to the halo alone (A_macro = identity: |ln|mu_NFW(d)|| = threshold), the literal
reading of the paper.

The root is found by scanning d on a log grid from ``d_max`` inwards to the first grid point
where the minimum reaches the threshold, then ``scipy.optimize.brentq`` in that bracket.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp
import numpy as np
from scipy.optimize import brentq

from jaxcab import lensing
from jaxcab.mass.base import LensProfile
from jaxcab.mass.nfw import NFW, m200_to_angles
from jaxcab.mocks.lens_sampling import as_rng

Z_LENS = 0.6
Z_SOURCE = 1.9
M200_RANGE = (1.0e7, 1.0e9)
"""M200 range of the log-uniform draw (M_sun)."""
SCATTER_DEX = 0.2
"""Log-normal scatter of c200 about the Diemer & Joyce (2019) median (dex)."""
THETA10_THRESHOLD = 0.1
"""|Delta ln|mu|| that defines theta_10."""
N_DIRECTIONS = 16
COLOSSUS_COSMOLOGY = "planck18"

_D_MIN = 1.0e-7  # arcsec: innermost distance scanned for theta_10
_D_MAX = 10.0  # arcsec: outermost
_N_SCAN = 121  # log grid points between them (10 per decade)


# ------------------------------------------------------------------------------------------
# concentration


_COLOSSUS: dict[str, Any] = {}


def _with_colossus(fn):
    """Run ``fn(cosmo)`` with colossus' current cosmology set to :data:`COLOSSUS_COSMOLOGY`,
    the previous current cosmology restored afterwards."""
    from colossus.cosmology import cosmology as cc

    if COLOSSUS_COSMOLOGY not in _COLOSSUS:
        previous = cc.current_cosmo
        _COLOSSUS[COLOSSUS_COSMOLOGY] = cc.setCosmology(COLOSSUS_COSMOLOGY)
        cc.setCurrent(previous)
    previous = cc.current_cosmo
    cosmo = _COLOSSUS[COLOSSUS_COSMOLOGY]
    cc.setCurrent(cosmo)
    try:
        return fn(cosmo)
    finally:
        cc.setCurrent(previous)


def concentration_dj19(m200, z: float = Z_LENS) -> np.ndarray:
    """Median c200c of Diemer & Joyce (2019) at mass ``m200`` (M_sun, 200 rho_crit) and
    redshift ``z``, from colossus (``model='diemer19'``, ``statistic='median'``)."""
    from colossus.halo import concentration

    m = np.asarray(m200, dtype=float)
    if not (np.all(np.isfinite(m)) and np.all(m > 0)):
        raise ValueError(f"m200 must be finite and > 0 (M_sun), got {m200!r}")
    if not (np.isfinite(z) and z >= 0):
        raise ValueError(f"z must be finite and >= 0, got {z!r}")

    def run(cosmo):
        return concentration.concentration(
            m * cosmo.h, "200c", float(z), model="diemer19", statistic="median"
        )

    return np.asarray(_with_colossus(run), dtype=float)


def sample_m200(
    seed: np.random.Generator | int | None = None,
    m200_range: tuple[float, float] = M200_RANGE,
    size: int | None = None,
):
    """M200 (M_sun) log-uniform in ``m200_range``."""
    lo, hi = (float(v) for v in m200_range)
    if not (0 < lo <= hi and np.isfinite(hi)):
        raise ValueError(f"m200_range must be 0 < low <= high, got {m200_range!r}")
    u = as_rng(seed).uniform(np.log10(lo), np.log10(hi), size=size)
    return 10.0**u


def sample_c200(
    seed: np.random.Generator | int | None,
    m200,
    z: float = Z_LENS,
    scatter_dex: float = SCATTER_DEX,
):
    """c200 = c_DJ19(m200, z) * 10^N(0, scatter_dex) (same shape as ``m200``)."""
    if not (np.isfinite(scatter_dex) and scatter_dex >= 0):
        raise ValueError(f"scatter_dex must be finite and >= 0, got {scatter_dex!r}")
    median = concentration_dj19(m200, z)
    return median * 10.0 ** (scatter_dex * as_rng(seed).standard_normal(np.shape(median)))


# ------------------------------------------------------------------------------------------
# theta_10


def _macro_hessian(lens: LensProfile | None, x_image, y_image) -> np.ndarray:
    if lens is None:
        return np.zeros(4)
    if x_image is None or y_image is None:
        raise ValueError("theta_10 with a macro lens needs x_image and y_image")
    return np.array([float(h) for h in lensing.hessian(lens, float(x_image), float(y_image))])


def _delta_m(nfw: NFW, h_macro: np.ndarray, d: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """|Delta ln|mu|| at the image for the halo at distance d (any shape) in directions psi."""
    dd, pp = np.meshgrid(np.atleast_1d(d), psi, indexing="ij")
    # halo at theta_img + d e_psi: the image sits at -d e_psi from the halo's centre
    f = lensing.hessian(nfw, jnp.asarray(-dd * np.cos(pp)), jnp.asarray(-dd * np.sin(pp)))
    fxx, fxy, fyx, fyy = (np.asarray(a) + h for a, h in zip(f, h_macro, strict=True))
    det = (1.0 - fxx) * (1.0 - fyy) - fxy * fyx
    mxx, mxy, myx, myy = h_macro
    det0 = (1.0 - mxx) * (1.0 - myy) - mxy * myx
    with np.errstate(divide="ignore"):
        return np.abs(np.log(np.abs(det0)) - np.log(np.abs(det)))


def theta_10(
    m200: float,
    c200: float,
    lens: LensProfile | None = None,
    x_image: float | None = None,
    y_image: float | None = None,
    *,
    z_lens: float = Z_LENS,
    z_source: float = Z_SOURCE,
    threshold: float = THETA10_THRESHOLD,
    n_directions: int = N_DIRECTIONS,
    cosmology=None,
) -> float:
    """theta_10 (arcsec) of an NFW halo (``m200`` M_sun, ``c200``) near the image at
    (``x_image``, ``y_image``) of the smooth ``lens`` (see the module docstring for the
    definition); ``lens=None``: the halo alone (|ln|mu_NFW(theta_10)|| = threshold).

    Raises ``ValueError`` if the threshold is not crossed between 1e-7" and 10" (a halo too
    light to reach it, or an image so close to a critical curve that even a distant halo
    does).
    """
    if not (np.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold must be finite and > 0, got {threshold!r}")
    if not (isinstance(n_directions, int | np.integer) and n_directions >= 1):
        raise ValueError(f"n_directions must be an integer >= 1, got {n_directions!r}")
    R_s, alpha_Rs = m200_to_angles(m200, c200, z_lens, z_source, cosmology)
    nfw = NFW(float(R_s), float(alpha_Rs))
    h_macro = _macro_hessian(lens, x_image, y_image)
    psi = np.linspace(0.0, 2.0 * np.pi, 1 if lens is None else int(n_directions), endpoint=False)

    def excess(d):
        return float(np.min(_delta_m(nfw, h_macro, np.array([d]), psi))) - threshold

    grid = np.geomspace(_D_MIN, _D_MAX, _N_SCAN)
    values = np.min(_delta_m(nfw, h_macro, grid, psi), axis=1) - threshold
    above = np.nonzero(values >= 0.0)[0]
    if above.size == 0:
        raise ValueError(
            f"theta_10: the halo (m200={m200:.3g}, c200={c200:.3g}) never changes ln|mu| by "
            f"{threshold} at distances >= {_D_MIN} arcsec"
        )
    k = int(above[-1])
    if k == _N_SCAN - 1:
        raise ValueError(
            f"theta_10: ln|mu| changes by more than {threshold} even with the halo "
            f"{_D_MAX} arcsec away (image too close to a critical curve?)"
        )
    return float(brentq(excess, grid[k], grid[k + 1], xtol=1e-12, rtol=1e-10))


# ------------------------------------------------------------------------------------------
# the draw


@dataclasses.dataclass(frozen=True)
class SubhaloParams:
    """One NFW subhalo: ``m200`` (M_sun), ``c200``, centre (arcsec), lens and source
    redshifts, the index of the image it perturbs and the theta_10 (arcsec) of its disk."""

    m200: float
    c200: float
    center_x: float
    center_y: float
    image_index: int
    theta_10: float
    z_lens: float = Z_LENS
    z_source: float = Z_SOURCE

    def lens(self, cosmology=None) -> NFW:
        """The halo as a jaxcab :class:`~jaxcab.mass.nfw.NFW` (astropy Planck18 by default)."""
        return NFW.from_m200(
            self.m200,
            self.c200,
            self.z_lens,
            self.z_source,
            center_x=self.center_x,
            center_y=self.center_y,
            cosmology=cosmology,
        )

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: (int(v) if k == "image_index" else float(v)) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SubhaloParams:
        try:
            return cls(**d)
        except TypeError as err:
            raise ValueError(f"not a SubhaloParams dict: {err}") from err


def sample_subhalo(
    seed: np.random.Generator | int | None,
    lens: LensProfile,
    x_images,
    y_images,
    image_index: int | None = None,
    *,
    z_lens: float = Z_LENS,
    z_source: float = Z_SOURCE,
    m200_range: tuple[float, float] = M200_RANGE,
    scatter_dex: float = SCATTER_DEX,
    threshold: float = THETA10_THRESHOLD,
    n_directions: int = N_DIRECTIONS,
    cosmology=None,
    max_draws: int = 50,
) -> SubhaloParams:
    """Draw a subhalo next to one image of the smooth ``lens``.

    Order of the variates: the image (uniform among ``x_images``, unless ``image_index`` is
    given; a variate is drawn either way), log10 M200, the c200 scatter, then the position:
    radius theta_10 sqrt(u) and angle 2 pi u' (uniform in the disk).

    Near a critical curve (a strongly anisotropic magnification matrix) some direction psi
    can leave |mu| unchanged at every distance, so no theta_10 disk exists (:func:`theta_10`
    raises): such a draw is rejected and the image, mass and concentration are drawn again
    (up to ``max_draws`` times, then ``ValueError``), so that every subhalo can produce the
    >~10% anomaly it is meant for. Draws that succeed first are unchanged by this rule.
    """
    rng = as_rng(seed)
    xs = np.asarray(x_images, dtype=float).ravel()
    ys = np.asarray(y_images, dtype=float).ravel()
    if xs.shape != ys.shape or xs.size == 0:
        raise ValueError(f"x_images, y_images must be equal-length, got {xs.shape}, {ys.shape}")
    if image_index is not None and not (0 <= int(image_index) < xs.size):
        raise ValueError(f"image_index must be in [0, {xs.size}), got {image_index!r}")
    errors = []
    for _ in range(max_draws):
        pick = int(rng.integers(xs.size))
        i = pick if image_index is None else int(image_index)
        m200 = float(sample_m200(rng, m200_range))
        c200 = float(sample_c200(rng, m200, z_lens, scatter_dex))
        try:
            t10 = theta_10(m200, c200, lens, xs[i], ys[i], z_lens=z_lens, z_source=z_source,
                           threshold=threshold, n_directions=n_directions,
                           cosmology=cosmology)
            break
        except ValueError as err:
            errors.append(f"image {i}: {err}")
    else:
        raise ValueError(f"sample_subhalo: no theta_10 disk in {max_draws} draws; last: "
                         f"{errors[-1]}")
    r = t10 * np.sqrt(rng.random())
    a = 2.0 * np.pi * rng.random()
    return SubhaloParams(
        m200=m200,
        c200=c200,
        center_x=float(xs[i] + r * np.cos(a)),
        center_y=float(ys[i] + r * np.sin(a)),
        image_index=i,
        theta_10=t10,
        z_lens=float(z_lens),
        z_source=float(z_source),
    )
