"""The figures users expect (matplotlib; imported on demand)."""

from jaxcab.plots.corner import FluxRatioSet, plot_flux_ratio_corner
from jaxcab.plots.fit import FitView, fit_view, plot_fit
from jaxcab.plots.lens import draw_cab_arcs, plot_lens_overview
from jaxcab.plots.mock import plot_mock

__all__ = ["FitView", "FluxRatioSet", "draw_cab_arcs", "fit_view", "plot_fit",
           "plot_flux_ratio_corner", "plot_lens_overview", "plot_mock"]
