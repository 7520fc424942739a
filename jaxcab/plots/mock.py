"""Figure of a mock (like the paper's Fig. mock_example)."""

from __future__ import annotations

import numpy as np

from jaxcab.solve import caustics


def plot_mock(mock, *, source_extent: float = 0.6, n_source: int = 200, data=None):
    """Three panels: the host galaxy in the source plane with the tangential caustic and the
    quasar; the data with the labelled quasar images (flux ratios relative to image 0) and the
    cutouts; the subhalo's 2 R_s circle when there is one. Returns the figure."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    t = mock.truth
    data = mock.data if data is None else data
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 5.2))
    bx, by = t.beta
    g = np.linspace(-source_extent, source_extent, n_source)
    xx, yy = np.meshgrid(bx + g, by + g)
    sb = np.asarray(mock.source_light.surface_brightness(xx, yy))
    ext = [bx - source_extent, bx + source_extent, by - source_extent, by + source_extent]
    ax0.imshow(sb, origin="lower", extent=ext, cmap="cubehelix")
    for curve in caustics(mock.smooth_lens).tangential:
        ax0.plot(curve[:, 0], curve[:, 1], "c-", lw=1)
    ax0.plot(bx, by, "*", color="orange", ms=10, label="quasar")
    ax0.set(xlim=ext[:2], ylim=ext[2:], xlabel=r"$\beta_x$ [arcsec]", ylabel=r"$\beta_y$ [arcsec]",
            title=f"source ({type(t.source).__name__.replace('Params', '')})")
    ax0.legend(loc="lower left", fontsize=8)

    f = mock.frame
    half = 0.5 * f.pixel_scale
    fext = [float(f.x[0]) - half, float(f.x[-1]) + half,
            float(f.y[0]) - half, float(f.y[-1]) + half]
    im = ax1.imshow(np.arcsinh(np.asarray(data) / mock.noise.sigma_bkg), origin="lower",
                    extent=fext, cmap="gray")
    fig.colorbar(im, ax=ax1, label=r"asinh(data / $\sigma_{\rm bkg}$)")
    flux = np.abs(t.observed_magnification)
    for i, (x, y) in enumerate(zip(t.x_images, t.y_images, strict=True)):
        ax1.annotate(f"{i}: {flux[i] / flux[0]:.2f}", (x, y), xytext=(8, 8),
                     textcoords="offset points", color="lime", fontsize=9)
    for c in mock.cutouts:
        x0 = float(f.x[c.col0]) - half
        y0 = float(f.y[c.row0]) - half
        ax1.add_patch(Rectangle((x0, y0), c.nx * f.pixel_scale, c.ny * f.pixel_scale,
                                fill=False, ec="w", lw=1))
    if t.subhalo is not None:
        nfw = t.subhalo.lens()
        ax1.add_patch(Circle((t.subhalo.center_x, t.subhalo.center_y), 2 * float(nfw.R_s),
                             fill=False, ec="limegreen", lw=1.5))
    ax1.set(xlabel="x [arcsec]", ylabel="y [arcsec]",
            title=f"{mock.case}, {t.configuration}: P_min = {mock.p_min:.0f}, "
                  f"SNR_arc = {mock.snr_arc:.0f}")
    fig.tight_layout()
    return fig
