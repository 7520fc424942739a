"""Distances and densities of a background cosmology, for converting physical halo parameters.

These helpers run at construction time, outside ``jit``: they call astropy and return NumPy
float64 values (scalars, or arrays where the redshifts are arrays). Any astropy cosmology object
is accepted; the default is Planck 2018 (``astropy.cosmology.Planck18``, flat LambdaCDM).

Units (physical, not comoving, and no little h):

- distances in Mpc; ``arcsec_per_kpc`` in arcsec per physical kpc at the lens;
- ``rho_crit`` in M_sun / Mpc^3 (``3 H(z)^2 / (8 pi G)``, astropy's value);
- ``sigma_crit`` in M_sun / Mpc^2, ``sigma_crit_arcsec2`` in M_sun / arcsec^2.

``sigma_crit`` uses the constants of lenstronomy 1.14.2 (``G = 6.67384e-11``,
``M_sun = 1.9891e30 kg``, ``Mpc = 3.08567758e22 m``), so that physical-to-angular conversions
here reproduce lenstronomy's ``LensCosmo`` (and so lenstronomy-made mocks) to 1e-10. With
astropy's CODATA-2018 / IAU constants ``sigma_crit`` would be 2.8e-4 (relative) larger.
``rho_crit`` comes from astropy and agrees with lenstronomy's hard-coded
``2.77536627e11 h^2 E(z)^2`` to 1e-9.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np
from astropy.cosmology import Cosmology

from jaxcab._checks import check_range

G_SI = 6.67384e-11
"""Gravitational constant [m^3 kg^-1 s^-2] (lenstronomy 1.14.2 value)."""
C_SI = 299792458.0
"""Speed of light [m / s]."""
M_SUN_KG = 1.9891e30
"""Solar mass [kg] (lenstronomy 1.14.2 value)."""
MPC_M = 3.08567758e22
"""Megaparsec [m] (lenstronomy 1.14.2 value)."""
ARCSEC_RAD = np.pi / 648000.0
"""One arcsecond in radians."""

_C2_4PIG = C_SI**2 / (4.0 * np.pi * G_SI) * MPC_M / M_SUN_KG  # c^2 / (4 pi G) [M_sun / Mpc]


def default_cosmology() -> Cosmology:
    """Planck 2018 flat LambdaCDM (``astropy.cosmology.Planck18``)."""
    from astropy.cosmology import Planck18

    return Planck18


def _cosmo(cosmology) -> Cosmology:
    if cosmology is None:
        return default_cosmology()
    if not isinstance(cosmology, Cosmology):
        raise TypeError(
            f"cosmology must be an astropy.cosmology.Cosmology, got {type(cosmology).__name__}"
        )
    return cosmology


def _redshift(name: str, z, lo: float = 0.0, lo_open: bool = False) -> np.ndarray:
    check_range(name, z, lo, lo_open=lo_open)
    return np.asarray(z, dtype=float)


def _pair(z_lens, z_source) -> tuple[np.ndarray, np.ndarray]:
    zl = _redshift("z_lens", z_lens, 0.0)
    zs = _redshift("z_source", z_source, 0.0)
    if not np.all(zs > zl):
        raise ValueError(
            f"z_source must exceed z_lens, got z_lens={zl.tolist()!r}, z_source={zs.tolist()!r}"
        )
    return zl, zs


def D_d(z_lens, cosmology=None):
    """Angular diameter distance observer -> lens [Mpc]. ``z_lens >= 0``."""
    zl = _redshift("z_lens", z_lens)
    return _cosmo(cosmology).angular_diameter_distance(zl).to_value(u.Mpc)


def D_s(z_source, cosmology=None):
    """Angular diameter distance observer -> source [Mpc]. ``z_source >= 0``."""
    zs = _redshift("z_source", z_source)
    return _cosmo(cosmology).angular_diameter_distance(zs).to_value(u.Mpc)


def D_ds(z_lens, z_source, cosmology=None):
    """Angular diameter distance lens -> source [Mpc]. Needs ``z_source > z_lens >= 0``."""
    zl, zs = _pair(z_lens, z_source)
    cosmo = _cosmo(cosmology)
    try:
        d = cosmo.angular_diameter_distance(zl, zs)
    except TypeError:  # astropy < 7: the two-redshift form has its own name
        d = cosmo.angular_diameter_distance_z1z2(zl, zs)
    return d.to_value(u.Mpc)


def rho_crit(z, cosmology=None):
    """Critical density of the universe at redshift ``z``, 3 H(z)^2 / (8 pi G) [M_sun / Mpc^3]."""
    zz = _redshift("z", z)
    return _cosmo(cosmology).critical_density(zz).to_value(u.M_sun / u.Mpc**3)


def sigma_crit(z_lens, z_source, cosmology=None):
    """Critical surface density c^2 D_s / (4 pi G D_d D_ds) [M_sun / Mpc^2 (physical)].

    Needs ``z_source > z_lens > 0``.
    """
    _redshift("z_lens", z_lens, 0.0, lo_open=True)
    cosmo = _cosmo(cosmology)
    return _C2_4PIG * D_s(z_source, cosmo) / (D_d(z_lens, cosmo) * D_ds(z_lens, z_source, cosmo))


def sigma_crit_arcsec2(z_lens, z_source, cosmology=None):
    """Critical surface density per solid angle at the lens [M_sun / arcsec^2]."""
    cosmo = _cosmo(cosmology)
    return sigma_crit(z_lens, z_source, cosmo) * (D_d(z_lens, cosmo) * ARCSEC_RAD) ** 2


def arcsec_per_kpc(z, cosmology=None):
    """Angle subtended by one physical kpc at redshift ``z > 0`` [arcsec / kpc]."""
    zz = _redshift("z", z, 0.0, lo_open=True)
    return 1.0e-3 / (D_d(zz, cosmology) * ARCSEC_RAD)
