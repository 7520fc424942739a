"""The figures users expect (matplotlib; imported on demand)."""

from jaxcab.plots.lens import draw_cab_arcs, plot_lens_overview
from jaxcab.plots.mock import plot_mock

__all__ = ["draw_cab_arcs", "plot_lens_overview", "plot_mock"]
