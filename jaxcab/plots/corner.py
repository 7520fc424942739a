"""Flux-ratio corner plot (like the paper's Fig. baseline_FR_prediction): the CAB posterior
(a Gaussian with the CAB estimator and covariance, and the noise realisations as points),
macromodel posteriors (NUTS draws) and the true flux ratios. Plain matplotlib."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from jaxcab.stats import PAIR_LABELS


@dataclasses.dataclass(frozen=True)
class FluxRatioSet:
    """One entry of :func:`plot_flux_ratio_corner`: a ``label``, a ``color``, and any of
    ``samples`` (n, 6) log flux ratios (histograms and small points), a Gaussian ``mean``
    (6,) and ``covariance`` (6, 6) (curves and 1/2-sigma ellipses), and ``points`` (m, 6)
    to mark (e.g. the CAB noise realisations, or a best fit without posterior: ticks on
    the diagonal)."""

    label: str
    color: str
    samples: np.ndarray | None = None
    mean: np.ndarray | None = None
    covariance: np.ndarray | None = None
    points: np.ndarray | None = None

    def __post_init__(self):
        if self.samples is None and self.mean is None and self.points is None:
            raise ValueError(f"{self.label}: give samples (n, 6), mean (6,) + covariance, "
                             f"or points (m, 6)")
        if self.points is not None and (np.ndim(self.points) != 2
                                        or np.shape(self.points)[-1] != 6):
            raise ValueError(f"{self.label}: points must be (m, 6), got {np.shape(self.points)}")
        if (self.mean is None) != (self.covariance is None):
            raise ValueError(f"{self.label}: mean and covariance go together")
        if self.samples is not None and np.shape(self.samples)[-1] != 6:
            raise ValueError(f"{self.label}: samples must be (n, 6), got {np.shape(self.samples)}")
        if self.mean is not None and (np.shape(self.mean) != (6,)
                                      or np.shape(self.covariance) != (6, 6)):
            raise ValueError(f"{self.label}: mean must be (6,) and covariance (6, 6)")


def _ellipse(mean2, cov2, k):
    w, v = np.linalg.eigh(cov2)
    t = np.linspace(0.0, 2.0 * np.pi, 100)
    circle = np.stack([np.cos(t), np.sin(t)])
    pts = v @ (np.sqrt(np.maximum(w, 0.0))[:, None] * circle) * k
    return mean2[0] + pts[0], mean2[1] + pts[1]


def plot_flux_ratio_corner(sets: Sequence[FluxRatioSet], truth: np.ndarray, *,
                           observed: np.ndarray | None = None, pairs: Sequence[int] = (0, 1, 2),
                           title: str = ""):
    """Corner plot of the log flux ratios ``pairs`` (indices into ``[F01, ..., F23]``;
    default F01, F02, F03) for each :class:`FluxRatioSet`, with the true values ``truth``
    (6,) as green lines and, when they differ (a subhalo), the ``observed`` ones (6,) as
    dotted orange lines. Returns the figure."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    pairs = [int(p) for p in pairs]
    if len(pairs) < 2 or any(not 0 <= p < 6 for p in pairs):
        raise ValueError(f"pairs must hold >= 2 indices in [0, 6), got {pairs}")
    truth = np.asarray(truth, dtype=float)
    n = len(pairs)
    fig, axes = plt.subplots(n, n, figsize=(2.6 * n + 0.8, 2.6 * n), squeeze=False)
    # axis ranges: cover every set's 3-sigma range and the truth
    lo, hi = np.full(6, np.inf), np.full(6, -np.inf)
    for s in sets:
        for arr in (s.samples, s.points):
            if arr is not None and len(arr):
                a = np.asarray(arr)
                lo = np.minimum(lo, np.percentile(a, 1, axis=0))
                hi = np.maximum(hi, np.percentile(a, 99, axis=0))
        if s.mean is not None:
            sd = np.sqrt(np.diag(s.covariance))
            lo, hi = np.minimum(lo, s.mean - 3 * sd), np.maximum(hi, s.mean + 3 * sd)
    for ref in (truth, observed):
        if ref is not None:
            lo, hi = np.minimum(lo, ref), np.maximum(hi, ref)
    pad = 0.08 * np.maximum(hi - lo, 1e-3)
    lo, hi = lo - pad, hi + pad
    show_obs = observed is not None and np.max(np.abs(np.asarray(observed) - truth)) > 1e-6
    for r, i in enumerate(pairs):
        for c, j in enumerate(pairs):
            ax = axes[r, c]
            if c > r:
                ax.set_visible(False)
                continue
            if r == c:
                grid = np.linspace(lo[i], hi[i], 200)
                for s in sets:
                    if s.samples is not None:
                        ax.hist(np.asarray(s.samples)[:, i], bins=30, range=(lo[i], hi[i]),
                                density=True, histtype="step", color=s.color)
                    if s.points is not None and s.samples is None and s.mean is None:
                        for v in np.asarray(s.points)[:, i]:
                            ax.axvline(v, color=s.color, lw=1.0, alpha=0.7)
                    if s.mean is not None:
                        sd = np.sqrt(s.covariance[i, i])
                        pdf = np.exp(-0.5 * ((grid - s.mean[i]) / sd) ** 2) / (
                            sd * np.sqrt(2 * np.pi))
                        ax.plot(grid, pdf, color=s.color, lw=1.5)
                ax.axvline(truth[i], color="g", lw=1.5)
                if show_obs:
                    ax.axvline(observed[i], color="orange", ls=":", lw=1.5)
                ax.set_yticks([])
                ax.set_xlim(lo[i], hi[i])
            else:
                for s in sets:
                    for arr, ms in ((s.samples, 1.0), (s.points, 6.0)):
                        if arr is not None:
                            a = np.asarray(arr)
                            ax.scatter(a[:, j], a[:, i], s=ms, color=s.color,
                                       alpha=0.25 if ms < 2 else 0.7, lw=0)
                    if s.mean is not None:
                        idx = np.ix_([j, i], [j, i])
                        for k in (1.0, 2.0):
                            ex, ey = _ellipse(s.mean[[j, i]], s.covariance[idx], k)
                            ax.plot(ex, ey, color=s.color, lw=1.2)
                ax.axvline(truth[j], color="g", lw=1.2)
                ax.axhline(truth[i], color="g", lw=1.2)
                ax.plot(truth[j], truth[i], "s", color="g", ms=4)
                if show_obs:
                    ax.axvline(observed[j], color="orange", ls=":", lw=1.2)
                    ax.axhline(observed[i], color="orange", ls=":", lw=1.2)
                ax.set_xlim(lo[j], hi[j])
                ax.set_ylim(lo[i], hi[i])
                if c == 0:
                    ax.set_ylabel(PAIR_LABELS[i])
            if r == n - 1:
                ax.set_xlabel(PAIR_LABELS[j])
            ax.tick_params(labelsize=7)
    handles = [Line2D([], [], color=s.color, lw=1.5, label=s.label) for s in sets]
    handles.append(Line2D([], [], color="g", lw=1.5, label="truth (smooth lens)"))
    if show_obs:
        handles.append(Line2D([], [], color="orange", ls=":", lw=1.5, label="observed"))
    fig.legend(handles=handles, loc="upper right", fontsize=9, frameon=False)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig
