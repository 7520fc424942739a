"""The figures users expect (matplotlib, imported inside the functions that draw). Each name
is imported when first used, so that ``from jaxcab.plots import plot_lens_overview`` does not
load the fit stack that ``plot_fit`` needs."""

from __future__ import annotations

from jaxcab._runtime import lazy_exports

_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("FluxRatioSet", "plot_flux_ratio_corner"), "jaxcab.plots.corner"),
    **dict.fromkeys(("FitView", "fit_view", "plot_fit"), "jaxcab.plots.fit"),
    **dict.fromkeys(("draw_cab_arcs", "plot_lens_overview"), "jaxcab.plots.lens"),
    "plot_mock": "jaxcab.plots.mock",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
