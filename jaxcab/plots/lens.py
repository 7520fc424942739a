"""Lens overview figure: magnification map, critical curves, caustics, images, CAB arcs."""

from __future__ import annotations

import numpy as np

from jaxcab.lensing import CurvedArcQuantities, magnification
from jaxcab.mass.base import LensProfile
from jaxcab.solve import Curves, Images


def draw_cab_arcs(ax, x0, y0, cab: CurvedArcQuantities, *, length=0.6, color="w", lw=1.5):
    """Draw, at each image (x0[i], y0[i]), the local CAB arc: the circle of curvature of radius
    1/s_tan around theta_c = theta0 - e_rad / s_tan, over an arc length ``length`` (arcsec)
    scaled by |lambda_tan|, and the radial eigenvector scaled by |lambda_rad|."""
    x0, y0 = np.atleast_1d(x0), np.atleast_1d(y0)
    phi = np.atleast_1d(np.asarray(cab.phi_tan))
    s = np.atleast_1d(np.asarray(cab.s_tan))
    lt = np.abs(np.atleast_1d(np.asarray(cab.lambda_tan)))
    lr = np.abs(np.atleast_1d(np.asarray(cab.lambda_rad)))
    for i in range(x0.size):
        e_tan = np.array([np.cos(phi[i]), np.sin(phi[i])])
        e_rad = np.array([e_tan[1], -e_tan[0]])  # e_tan is e_rad turned by +pi/2
        half = 0.5 * length * min(lt[i], 8.0) / 4.0
        r = 1.0 / s[i]
        center = np.array([x0[i], y0[i]]) - e_rad * r
        a0 = np.arctan2(e_rad[1], e_rad[0])
        da = half / abs(r)
        ang = np.linspace(a0 - da, a0 + da, 50)
        sign = np.sign(r)
        ax.plot(center[0] + sign * abs(r) * np.cos(ang), center[1] + sign * abs(r) * np.sin(ang),
                color=color, lw=lw)
        rad = 0.5 * length * min(lr[i], 4.0) / 4.0
        ax.plot([x0[i] - e_rad[0] * rad, x0[i] + e_rad[0] * rad],
                [y0[i] - e_rad[1] * rad, y0[i] + e_rad[1] * rad], color=color, lw=lw, ls="--")


def plot_lens_overview(
    lens: LensProfile,
    beta: tuple[float, float],
    images: Images,
    cab: CurvedArcQuantities,
    critical: Curves,
    caustic: Curves,
    *,
    extent: float,
    n_pix: int = 300,
    title: str = "",
):
    """Two panels: image plane (log|mu| map, critical curves, images, CAB arcs) and source
    plane (caustics, source). Returns the matplotlib figure."""
    import matplotlib.pyplot as plt

    g = np.linspace(-extent, extent, n_pix)
    xx, yy = np.meshgrid(g, g)
    mu = np.asarray(magnification(lens, xx, yy))
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 5.2))
    im = ax0.imshow(np.log10(np.abs(mu)), origin="lower", extent=[-extent, extent] * 2,
                    cmap="magma", vmin=-1, vmax=2)
    fig.colorbar(im, ax=ax0, label=r"$\log_{10}|\mu|$")
    for kind, style in (("tangential", "c-"), ("radial", "y-")):
        for ax, curves, what in ((ax0, critical, "critical"), (ax1, caustic, "caustic")):
            for k, curve in enumerate(getattr(curves, kind)):
                label = f"{kind} {what}" if k == 0 else None
                ax.plot(curve[:, 0], curve[:, 1], style, lw=1, label=label)
    draw_cab_arcs(ax0, images.x, images.y, cab, length=0.3 * extent)
    for i, (x, y) in enumerate(zip(images.x, images.y, strict=True)):
        ax0.plot(x, y, "o", ms=6, mfc="none", mec="lime")
        ax0.annotate(str(i), (x, y), xytext=(6, 6), textcoords="offset points", color="lime")
    ax0.set(xlabel="x [arcsec]", ylabel="y [arcsec]", title=title or "image plane")
    ax0.legend(loc="lower left", fontsize=8)
    ax1.plot(beta[0], beta[1], "*", color="orange", ms=12, label="source")
    ax1.set_aspect("equal")
    ax1.set(xlabel=r"$\beta_x$ [arcsec]", ylabel=r"$\beta_y$ [arcsec]", title="source plane")
    ax1.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return fig
