"""Figures of Fisher forecast curves (:mod:`jaxcab.fit.forecast_scan`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: axis labels of the scanned settings
_XLABELS = {
    "value": None,
    "snr_arc": r"SNR$_{\rm arc}$",
    "p_min": r"$P_{\rm min}$",
    "brightness": "host brightness factor",
    "cutout_size": "cutout size [pixels]",
    "psf_sigma": r"PSF $\sigma$ [arcsec]",
    "pixel_scale": "pixel size [arcsec]",
    "n_max": r"shapelet order $n_{\rm max}$",
}


def plot_scan(scan, ax=None, *, x: str = "value", pairs: Sequence[int] | None = None,
              logx: bool | None = None, logy: bool = True, title: str | None = None):
    """sigma(F_ij) of one :class:`~jaxcab.fit.forecast_scan.ScanResult` against ``x``
    (``"value"``: the scanned setting, ``"snr_arc"`` or ``"p_min"``), one line per flux
    ratio (``pairs``: indices into ``scan.labels``, default all six). Log axes by default
    for brightness-like abscissae. Returns the axes."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 3.8))
    xs = scan.x(x)
    pairs = range(len(scan.labels)) if pairs is None else pairs
    order = np.argsort(xs)
    for k in pairs:
        ax.plot(xs[order], scan.sigma[order, k], "o-", ms=3, lw=1.2,
                label=rf"$F_{{{scan.labels[k][1:]}}}$")
    if logx is None:
        logx = x in ("snr_arc", "p_min") or scan.name == "brightness"
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    label = _XLABELS.get(scan.name if x == "value" else x) or scan.name
    ax.set(xlabel=label, ylabel=r"Fisher $\sigma(F_{ij})$",
           title=title if title is not None else f"{scan.method}: {label}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2)
    if not scan.complete:
        ax.text(0.02, 0.02, "interrupted", transform=ax.transAxes, color="red", fontsize=8)
    return ax


def plot_scans(scans: Sequence, *, x: str | Sequence[str] = "value", ncols: int = 3,
               pairs: Sequence[int] | None = None):
    """A grid of :func:`plot_scan` panels, one per scan (``x`` one abscissa for all or one
    per scan). Returns the figure."""
    import matplotlib.pyplot as plt

    scans = list(scans)
    if not scans:
        raise ValueError("plot_scans needs at least one scan")
    xs = [x] * len(scans) if isinstance(x, str) else list(x)
    if len(xs) != len(scans):
        raise ValueError(f"{len(xs)} abscissae for {len(scans)} scans")
    ncols = min(ncols, len(scans))
    nrows = -(-len(scans) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.7 * nrows), squeeze=False)
    for ax, scan, xi in zip(axes.ravel(), scans, xs, strict=False):
        plot_scan(scan, ax, x=xi, pairs=pairs)
    for ax in axes.ravel()[len(scans):]:
        ax.set_visible(False)
    fig.tight_layout()
    return fig
