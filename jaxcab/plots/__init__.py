"""The figures users expect (matplotlib; imported on demand)."""

from jaxcab.plots.lens import draw_cab_arcs, plot_lens_overview

__all__ = ["draw_cab_arcs", "plot_lens_overview"]
