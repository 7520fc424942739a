"""Fit panels (like the paper's Fig. baseline_CAB_fit): per cutout the data, the best-fit model,
the normalised residuals and the magnification map of the fitted lens with the CAB arcs drawn
at the images.

:func:`fit_view` evaluates a fit once (numpy arrays only: a :class:`FitView`, which can be
stored and plotted later without JAX); :func:`plot_fit` draws it.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from jaxcab.fit.results import CABResult, FitResult
from jaxcab.imaging.noise import variance
from jaxcab.lensing import CurvedArcQuantities, curved_arc_quantities, magnification
from jaxcab.likelihood.imaging import log_likelihood
from jaxcab.likelihood.problem import make_data, problem_for
from jaxcab.plots.lens import draw_cab_arcs
from jaxcab.vocabulary import METHOD_LABELS

#: the :class:`FitView` array fields, in storage order
VIEW_ARRAYS = ("data", "model", "residual", "mask", "extents", "log_mu_fit", "log_mu_true",
               "x_fit", "y_fit", "cab_fit", "x_true", "y_true", "cab_true")


@dataclasses.dataclass(frozen=True, eq=False)
class FitView:
    """What the fit panels show, as numpy arrays (cutout axis first, padded to the largest
    cutout as the likelihood's stacks; ``mask`` True on real pixels).

    ``data``, ``model`` (n_cut, H, W) counts/s; ``residual`` (data - model) / sigma with the
    likelihood's model-based variance; ``extents`` (n_cut, 4) ``[x_min, x_max, y_min, y_max]``
    (arcsec, pixel edges, of the padded window); ``log_mu_fit``, ``log_mu_true``
    (n_cut, H, W) log10 |mu| of the fitted lens (each cutout's own CAB lens for a CAB fit) and
    of the true smooth lens at the pixel centres; ``x_fit``, ``y_fit`` (4,) fitted image
    positions, ``cab_fit`` (5, 4) their CAB quantities (``CurvedArcQuantities`` order);
    ``x_true``, ``y_true``, ``cab_true`` the same for the truth; ``method`` a label,
    ``chi2`` and ``n_pixels`` of the shown fit, ``realization`` the noise realisation shown
    (None: the mock's data).
    """

    method: str
    data: np.ndarray
    model: np.ndarray
    residual: np.ndarray
    mask: np.ndarray
    extents: np.ndarray
    log_mu_fit: np.ndarray
    log_mu_true: np.ndarray
    x_fit: np.ndarray
    y_fit: np.ndarray
    cab_fit: np.ndarray
    x_true: np.ndarray
    y_true: np.ndarray
    cab_true: np.ndarray
    chi2: float
    n_pixels: int
    realization: int | None = None

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in VIEW_ARRAYS}

    def meta(self) -> dict:
        return {"method": self.method, "chi2": float(self.chi2), "n_pixels": int(self.n_pixels),
                "realization": self.realization}

    @classmethod
    def from_parts(cls, arrays: dict[str, np.ndarray], meta: dict) -> FitView:
        return cls(**{k: np.asarray(arrays[k]) for k in VIEW_ARRAYS}, **meta)


def _log_mu(lens, x, y) -> np.ndarray:
    mu = np.abs(np.asarray(magnification(lens, x, y)))
    return np.log10(np.maximum(mu, 1e-6))


def fit_view(mock, result: FitResult | CABResult, *, image=None, realization: int | None = None,
             method: str | None = None) -> FitView:
    """The :class:`FitView` of ``result`` on ``mock``.

    ``image``: the frame image (ny, nx) the fit saw (default: ``mock.data``). For a
    :class:`CABResult` pass the noise realisation ``realization`` (index into its
    ``params``) and that realisation's image (``fit_cab`` draws them with
    ``mock.noise_realizations(n, PRNGKey(seed))``; pass ``images=`` to ``fit_cab`` to keep
    them); default realisation: the sampled one, else the first converged one.
    """
    problem = problem_for(mock)
    image = mock.data if image is None else np.asarray(image)
    if image.shape != mock.frame.shape:
        raise ValueError(f"image must be a frame image {mock.frame.shape}, got {image.shape}")
    data = make_data(problem, image, mock.noise)
    t = mock.truth
    m = t.lens_params.macro
    center = dict(center_x=m.center_x, center_y=m.center_y)
    gx, gy = [], []
    extents = []
    half = 0.5 * mock.frame.pixel_scale
    n_cut, h, w = problem.shape
    for c in mock.cutouts:
        x, y = mock.frame.window(c.row0, c.col0, h, w).coordinates()
        gx.append(np.asarray(x))
        gy.append(np.asarray(y))
        extents.append([x[0, 0] - half, x[0, -1] + half, y[0, 0] - half, y[-1, 0] + half])
    gx, gy = np.stack(gx), np.stack(gy)

    if isinstance(result, CABResult):
        if realization is None:
            ok = np.flatnonzero(result.converged)
            realization = (result.sampled_realization if result.sampled_realization is not None
                           else int(ok[0]) if ok.size else 0)
        n_s = result.per_realization.shape[0]
        if not 0 <= realization < n_s:
            raise ValueError(f"realization must be in [0, {n_s}), got {realization}")
        params = {k: jnp.asarray(v[realization]) for k, v in result.params.items()}
        label = method or METHOD_LABELS[result.method]
        lenses = result.model.lens(params)
        log_mu_fit = np.stack([_log_mu(lenses[k], gx[k], gy[k]) for k in range(n_cut)])
        cab_fit = np.stack([np.asarray(params[n]) for n in CurvedArcQuantities._fields])
    elif isinstance(result, FitResult):
        params = {k: jnp.asarray(v) for k, v in result.params.items()}
        label = method or METHOD_LABELS[result.method]
        lens = result.model.lens(params)
        log_mu_fit = _log_mu(lens, gx, gy)
        c0 = np.asarray(params["center_lens"])
        cab = curved_arc_quantities(lens, params["ps_x"], params["ps_y"],
                                    center_x=float(c0[0]), center_y=float(c0[1]))
        cab_fit = np.stack([np.asarray(v) for v in cab])
    else:
        raise ValueError(f"result must be a FitResult or CABResult, got {type(result).__name__}")
    res = log_likelihood(problem, data, *result.model.build(params))
    model = np.asarray(res.model)
    mask = np.asarray(problem.mask)
    sigma = np.sqrt(np.asarray(variance(jnp.asarray(model), mock.noise)))
    d = np.asarray(data.data)
    resid = np.where(mask, (d - model) / sigma, 0.0)
    cab_true = np.stack([np.asarray(v) for v in curved_arc_quantities(
        mock.smooth_lens, t.x_images, t.y_images, **center)])
    return FitView(
        method=label, data=d, model=model, residual=resid, mask=mask,
        extents=np.asarray(extents, dtype=float), log_mu_fit=log_mu_fit,
        log_mu_true=_log_mu(mock.smooth_lens, gx, gy),
        x_fit=np.asarray(params["ps_x"]), y_fit=np.asarray(params["ps_y"]), cab_fit=cab_fit,
        x_true=np.asarray(t.x_images), y_true=np.asarray(t.y_images), cab_true=cab_true,
        chi2=float(res.chi2), n_pixels=int(res.n_pixels), realization=realization,
    )


def _crop(a, mask_k):
    rows = np.flatnonzero(mask_k.any(axis=1))
    cols = np.flatnonzero(mask_k.any(axis=0))
    return a[: rows[-1] + 1, : cols[-1] + 1]


def _crop_extent(ext, mask_k, shape):
    h, w = shape
    ny = np.flatnonzero(mask_k.any(axis=1))[-1] + 1
    nx = np.flatnonzero(mask_k.any(axis=0))[-1] + 1
    dx = (ext[1] - ext[0]) / w
    dy = (ext[3] - ext[2]) / h
    return [ext[0], ext[0] + nx * dx, ext[2], ext[2] + ny * dy]


def _one(cab: CurvedArcQuantities, k: int) -> CurvedArcQuantities:
    return CurvedArcQuantities(*(np.asarray(v)[k:k + 1] for v in cab))


def plot_fit(view: FitView, *, title: str = "", residual_range: float = 4.0):
    """Five rows x one column per cutout: data, model, normalised residuals (clipped to
    +-``residual_range``), log10 |mu| of the fitted lens with its CAB arcs at the fitted
    images (white; the true arcs in cyan underneath), and log10 |mu| of the true smooth lens
    with the true arcs (cyan; radial eigenvector dashed). Returns the matplotlib figure."""
    import matplotlib.pyplot as plt

    n_cut = view.data.shape[0]
    fig, axes = plt.subplots(5, n_cut, figsize=(2.7 * n_cut + 0.8, 13.0), squeeze=False)
    # one asinh stretch for data and model, softened at 5% of the brightest data pixel
    scale = 0.05 * max(float(np.max(np.abs(view.data[view.mask]))), 1e-30)
    lo = float(np.arcsinh(np.min(view.data[view.mask]) / scale))
    hi = float(np.arcsinh(np.max(view.data[view.mask]) / scale))
    cab_fit = CurvedArcQuantities(*view.cab_fit)
    cab_true = CurvedArcQuantities(*view.cab_true)
    for k in range(n_cut):
        mk = view.mask[k]
        ext = _crop_extent(view.extents[k], mk, mk.shape)
        kw = dict(origin="lower", extent=ext)
        im0 = axes[0, k].imshow(np.arcsinh(_crop(view.data[k], mk) / scale), cmap="gray",
                                vmin=lo, vmax=hi, **kw)
        axes[1, k].imshow(np.arcsinh(_crop(view.model[k], mk) / scale), cmap="gray", vmin=lo,
                          vmax=hi, **kw)
        im2 = axes[2, k].imshow(_crop(view.residual[k], mk), cmap="RdBu_r",
                                vmin=-residual_range, vmax=residual_range, **kw)
        im3 = axes[3, k].imshow(_crop(view.log_mu_fit[k], mk), cmap="magma", vmin=-0.5,
                                vmax=2.0, **kw)
        axes[4, k].imshow(_crop(view.log_mu_true[k], mk), cmap="magma", vmin=-0.5, vmax=2.0,
                          **kw)
        length = 0.4 * (ext[1] - ext[0])
        for ax in axes[3:, k]:  # the true arcs (cyan) under the fitted ones (white)
            draw_cab_arcs(ax, view.x_true[k:k + 1], view.y_true[k:k + 1], _one(cab_true, k),
                          length=length, color="c", lw=2.5)
        draw_cab_arcs(axes[3, k], view.x_fit[k:k + 1], view.y_fit[k:k + 1], _one(cab_fit, k),
                      length=length, color="w", lw=1.2)
        for ax in axes[3:, k]:
            ax.set_xlim(ext[:2])
            ax.set_ylim(ext[2:])
        mu_f = abs(cab_fit.lambda_rad[k] * cab_fit.lambda_tan[k])
        mu_t = abs(cab_true.lambda_rad[k] * cab_true.lambda_tan[k])
        axes[0, k].set_title(f"image {k}")
        axes[3, k].set_title(f"|mu| = {mu_f:.2f}", fontsize=8)
        axes[4, k].set_title(f"|mu| = {mu_t:.2f}", fontsize=8)
        for row in range(5):
            axes[row, k].tick_params(labelsize=6)
    for row, (name, im) in enumerate((("data", im0), ("model", None),
                                      ("(data - model) / sigma", im2),
                                      ("fit: log10 |mu|, CAB arcs", im3),
                                      ("truth: log10 |mu|, CAB arcs", im3))):
        axes[row, 0].set_ylabel(name, fontsize=9)
        if im is not None:
            fig.colorbar(im, ax=list(axes[row]), fraction=0.02, pad=0.01)
    red = view.chi2 / max(view.n_pixels, 1)
    fig.suptitle(f"{title + ': ' if title else ''}{view.method} fit, chi2 / pixel = {red:.2f}"
                 "  (white: fit, cyan: truth)", fontsize=11)
    return fig
