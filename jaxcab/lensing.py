"""Lensing quantities of any lens, as free functions taking the lens as their first argument.

Conventions: angles in arcsec; ``hessian`` returns ``(f_xx, f_xy, f_yx, f_yy)`` with
``f_ij = d alpha_i / d theta_j`` (symmetric for a potential lens); the lensing Jacobian is
``A = 1 - H`` and the magnification ``mu = 1 / det A`` (signed: negative for saddle images).
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxcab._checks import not_centre
from jaxcab.mass.base import LensProfile, _broadcast, _hessian_by_autodiff
from jaxcab.mass.curved_arc import CurvedArcSIE, CurvedArcSIS

Coord = Float[ArrayLike, "*shape"]
Field = Float[Array, "*shape"]


def ray_shoot(lens: LensProfile, x: Coord, y: Coord) -> tuple[Field, Field]:
    """Source-plane position beta = theta - alpha(theta) (arcsec)."""
    x, y = _broadcast(x, y)
    ax, ay = lens.deflection(x, y)
    return x - ax, y - ay


def hessian(lens: LensProfile, x: Coord, y: Coord) -> tuple[Field, Field, Field, Field]:
    """Hessian of the potential (f_xx, f_xy, f_yx, f_yy) = d alpha_i / d theta_j, by autodiff."""
    return _hessian_by_autodiff(lens, x, y)


def jacobian(lens: LensProfile, x: Coord, y: Coord) -> Float[Array, "*shape 2 2"]:
    """Lensing Jacobian A_ij = delta_ij - d alpha_i / d theta_j, shape (*shape, 2, 2)."""
    f_xx, f_xy, f_yx, f_yy = hessian(lens, x, y)
    row0 = jnp.stack([1.0 - f_xx, -f_xy], axis=-1)
    row1 = jnp.stack([-f_yx, 1.0 - f_yy], axis=-1)
    return jnp.stack([row0, row1], axis=-2)


def magnification(lens: LensProfile, x: Coord, y: Coord) -> Field:
    """Signed point-source magnification mu = 1 / det(A)."""
    f_xx, f_xy, f_yx, f_yy = hessian(lens, x, y)
    det = (1.0 - f_xx) * (1.0 - f_yy) - f_xy * f_yx
    return 1.0 / det


def convergence(lens: LensProfile, x: Coord, y: Coord) -> Field:
    """kappa = (f_xx + f_yy) / 2 from the autodiff Hessian (see also ``lens.convergence``)."""
    f_xx, _, _, f_yy = hessian(lens, x, y)
    return 0.5 * (f_xx + f_yy)


def shear(lens: LensProfile, x: Coord, y: Coord) -> tuple[Field, Field]:
    """Shear components (gamma_1, gamma_2) = ((f_xx - f_yy) / 2, f_xy)."""
    f_xx, f_xy, f_yx, f_yy = hessian(lens, x, y)
    return 0.5 * (f_xx - f_yy), 0.5 * (f_xy + f_yx)


class CurvedArcQuantities(NamedTuple):
    """Curved Arc Basis quantities at image-plane points (paper §2.3), each of shape ``*shape``.

    - ``lambda_rad``, ``lambda_tan``: signed radial and tangential stretches (inverse
      eigenvalues of the Jacobian A). As lenstronomy, the tangential one belongs to the
      smaller eigenvalue of A, 1 - kappa - |gamma|, and the radial one to 1 - kappa + |gamma|:
      lambda_tan < 0 for saddle images, both < 0 inside the radial critical curve.
    - ``phi_tan``: angle of e_tan (rad, CCW from +x, in (-pi, pi]). As lenstronomy, e_rad is
      oriented away from the reference centre (default: the origin), e_rad . (theta - c) >= 0,
      and e_tan is e_rad turned by +pi/2 (counter-clockwise).
    - ``s_tan``: d phi_tan / d e_tan (1/arcsec), signed: > 0 when the centre of curvature
      theta_c = theta - e_rad / s_tan lies on the side of the reference centre, as for arcs
      around a lens at the origin; lenstronomy's ``curvature`` is |s_tan|.
    - ``dtan_lambda_tan``: d lambda_tan / d e_tan (1/arcsec); lenstronomy's ``dtan_dtan`` is
      ``dtan_lambda_tan / lambda_tan``.

    Where the shear vanishes the eigenvectors are undefined: e_tan is then taken along +x (or
    -x) so that the values stay finite.
    """

    lambda_rad: Field
    lambda_tan: Field
    phi_tan: Field
    s_tan: Field
    dtan_lambda_tan: Field


def _kappa_gamma(lens: LensProfile, p: Array) -> Array:
    """[kappa, gamma_1, gamma_2] at one point p = (x, y), from the autodiff Hessian."""

    def alpha(q):
        ax, ay = lens.deflection(q[0], q[1])
        return jnp.stack([ax, ay])

    h = jax.jacfwd(alpha)(p)
    return jnp.stack(
        [0.5 * (h[0, 0] + h[1, 1]), 0.5 * (h[0, 0] - h[1, 1]), 0.5 * (h[0, 1] + h[1, 0])]
    )


def _cab_point(lens: LensProfile, p: Array, c: Array) -> Array:
    kg = _kappa_gamma(lens, p)
    grad = jax.jacfwd(_kappa_gamma, argnums=1)(lens, p)  # (3, 2): d[kappa, g1, g2]/d(x, y)
    kappa, g1, g2 = kg[0], kg[1], kg[2]
    g_sq = g1**2 + g2**2
    ok = not_centre(g_sq)  # NaN (a NaN point or lens) propagates to every output
    g1s = jnp.where(ok, g1, 1.0)
    g2s = jnp.where(ok, g2, 0.0)
    gsq_s = jnp.where(ok, g_sq, 1.0)
    gamma = jnp.where(ok, jnp.sqrt(gsq_s), 0.0)
    lambda_rad = 1.0 / (1.0 - kappa + gamma)
    lambda_tan = 1.0 / (1.0 - kappa - gamma)
    # principal shear axis: eigenvector of A for 1 - kappa - |gamma|, i.e. +-e_tan
    phi_g = 0.5 * jnp.arctan2(g2s, g1s)
    t0 = jnp.stack([jnp.cos(phi_g), jnp.sin(phi_g)])
    r0 = jnp.stack([-t0[1], t0[0]])
    sign = jnp.where(jnp.dot(r0, p - c) < 0.0, -1.0, 1.0)
    e_tan = -sign * t0  # e_rad = sign * r0 and e_tan = e_rad turned by +90 deg
    grad_phi = jnp.where(ok, (g1s * grad[2] - g2s * grad[1]) / (2.0 * gsq_s), 0.0)
    grad_gamma = jnp.where(ok, (g1s * grad[1] + g2s * grad[2]) / jnp.sqrt(gsq_s), 0.0)
    grad_lambda_tan = lambda_tan**2 * (grad[0] + grad_gamma)
    return jnp.stack(
        [
            lambda_rad,
            lambda_tan,
            jnp.arctan2(e_tan[1], e_tan[0]),
            jnp.dot(e_tan, grad_phi),
            jnp.dot(e_tan, grad_lambda_tan),
        ]
    )


@eqx.filter_jit
def _cab_points(lens: LensProfile, pts: Array, c: Array) -> Array:
    # compiled once per lens structure and shape: eager vmap(jacfwd(jacfwd)) dispatches (and
    # compiles) hundreds of primitives one by one
    return jax.vmap(lambda p: _cab_point(lens, p, c))(pts)


def curved_arc_quantities(
    lens: LensProfile,
    x: Coord,
    y: Coord,
    *,
    center_x: float = 0.0,
    center_y: float = 0.0,
) -> CurvedArcQuantities:
    """CAB quantities of any lens at image-plane points (see :class:`CurvedArcQuantities`).

    Eigen-decomposition of the autodiff Jacobian in closed form (kappa, gamma) and derivatives
    along e_tan by one more level of forward-mode autodiff. ``center_x``, ``center_y``
    (arcsec) fix the orientation of e_rad (away from that point), as ``ra_0, dec_0`` in
    lenstronomy's ``radial_tangential_stretch``. Vectorised over broadcast ``x``, ``y``.
    """
    x, y = _broadcast(x, y)
    shape = x.shape
    c = jnp.stack([jnp.asarray(center_x, jnp.float64), jnp.asarray(center_y, jnp.float64)])
    pts = jnp.stack([x.ravel(), y.ravel()], axis=-1)
    out = _cab_points(lens, pts, c)
    return CurvedArcQuantities(*(out[:, i].reshape(shape) for i in range(5)))


def cab_from_lens(
    lens: LensProfile,
    x0: Coord,
    y0: Coord,
    *,
    profile: type[CurvedArcSIE] | type[CurvedArcSIS] = CurvedArcSIE,
    center_x: float = 0.0,
    center_y: float = 0.0,
) -> CurvedArcSIE | CurvedArcSIS:
    """The CAB model ``profile`` (:class:`~jaxcab.mass.curved_arc.CurvedArcSIE`, the default,
    or :class:`~jaxcab.mass.curved_arc.CurvedArcSIS`) with the CAB quantities of ``lens`` at
    theta0 = (x0, y0) (arcsec) and alpha0 = alpha_lens(theta0): it maps theta0 to the lens's
    source position and has the lens's Jacobian and s_tan there, and for the SIE its
    dtan_lambda_tan too (the SIS has none). ``center_x/y`` orient e_rad as in
    :func:`curved_arc_quantities`. ``x0``, ``y0`` of shape (n,) give a model with fields of
    shape (n,) (sum it with :class:`~jaxcab.mass.base.StackedLens`).
    """
    if profile is not CurvedArcSIE and profile is not CurvedArcSIS:
        raise TypeError(f"cab_from_lens: profile must be CurvedArcSIE or CurvedArcSIS, "
                        f"got {profile!r}")
    c = curved_arc_quantities(lens, x0, y0, center_x=center_x, center_y=center_y)
    ax, ay = lens.deflection(x0, y0)
    if profile is CurvedArcSIS:
        return CurvedArcSIS(x0, y0, c.lambda_rad, c.lambda_tan, c.s_tan, c.phi_tan, ax, ay)
    return CurvedArcSIE(
        x0, y0, c.lambda_rad, c.lambda_tan, c.s_tan, c.phi_tan, c.dtan_lambda_tan, ax, ay
    )


def finite_source_magnification(
    lens: LensProfile,
    x_img: Coord,
    y_img: Coord,
    fwhm: Coord,
    *,
    n_grid: int = 101,
    n_sigma: float = 6.0,
    signed: bool = False,
) -> Field:
    """Magnification of a circular Gaussian source (FWHM ``fwhm`` arcsec, source plane) centred
    on the source position of each image, beta = ray_shoot(theta_img).

    Each image is ray traced on an ``n_grid`` x ``n_grid`` grid aligned with its (e_tan, e_rad)
    that spans +-``n_sigma`` sigma |lambda_tan| tangentially and +-(``n_sigma`` sigma
    |lambda_rad| + |s_tan| L_tan² / 2) radially (the second term follows the bending of the
    arc); the lensed surface brightness is summed and divided by the source's total flux.
    The grid only sees the neighbourhood of the image, so the source must be small compared
    with the image separations, and the grid grows without bound near a critical curve.

    Returns |mu| (the flux ratio, positive) by default; ``signed=True`` multiplies by the
    parity sign(det A) at the image. Shape: broadcast of ``x_img``, ``y_img``, ``fwhm``.
    """
    x_img, y_img = _broadcast(x_img, y_img)
    fwhm = jnp.broadcast_to(jnp.asarray(fwhm, jnp.float64), x_img.shape)
    mu = _finite_source_flat(lens, x_img.ravel(), y_img.ravel(), fwhm.ravel(), n_grid, n_sigma)
    mu = mu.reshape(x_img.shape)
    if signed:
        mu = mu * jnp.sign(magnification(lens, x_img, y_img))
    return mu


@eqx.filter_jit
def _finite_source_flat(lens, x_img, y_img, fwhm, n_grid: int, n_sigma: float):
    cq = curved_arc_quantities(lens, x_img, y_img)
    bx, by = ray_shoot(lens, x_img, y_img)
    unit = jnp.linspace(-1.0, 1.0, n_grid)

    def one(x0, y0, fw, lam_r, lam_t, phi_t, s_t, bx0, by0):
        sigma = fw / (2.0 * jnp.sqrt(2.0 * jnp.log(2.0)))
        half_t = n_sigma * sigma * jnp.abs(lam_t)
        half_r = n_sigma * sigma * jnp.abs(lam_r) + 0.5 * jnp.abs(s_t) * half_t**2
        et = jnp.stack([jnp.cos(phi_t), jnp.sin(phi_t)])
        er = jnp.stack([jnp.sin(phi_t), -jnp.cos(phi_t)])
        u = half_t * unit[:, None]
        v = half_r * unit[None, :]
        gx = x0 + u * et[0] + v * er[0]
        gy = y0 + u * et[1] + v * er[1]
        sx, sy = ray_shoot(lens, gx, gy)
        surface = jnp.exp(-((sx - bx0) ** 2 + (sy - by0) ** 2) / (2.0 * sigma**2))
        cell = (2.0 * half_t / (n_grid - 1)) * (2.0 * half_r / (n_grid - 1))
        return jnp.sum(surface) * cell / (2.0 * jnp.pi * sigma**2)

    return jax.vmap(one)(x_img, y_img, fwhm, *cq[:4], bx, by)
