"""jaxcab: JAX-native, differentiable strong-lens modelling of quads with Curved Arc Basis models.

Importing jaxcab switches JAX to float64 (:func:`jaxcab._runtime.enable_float64`) and imports
nothing else: each name below, and each sub-package (``jaxcab.fit``, ``jaxcab.io``, ...), is
imported when first used, so that ``import jaxcab`` and ``jaxcab --help`` are quick and the
optional parts (NUTS, campaigns, COOLEST, figures) load only when asked for.
"""

from __future__ import annotations

from jaxcab._runtime import enable_float64, lazy_exports

enable_float64()

__version__ = "0.1.0"

# name -> the module it is imported from when first used (the public door of each layer)
_EXPORTS: dict[str, str] = {
    # mass profiles
    **dict.fromkeys(("CompositeLens", "LensProfile", "StackedLens", "stack"), "jaxcab.mass.base"),
    **dict.fromkeys(("CurvedArcSIE", "CurvedArcSIS"), "jaxcab.mass.curved_arc"),
    "CurvedArcTan3": "jaxcab.mass.curved_arc_tan3",
    "EPL": "jaxcab.mass.epl",
    "EllipticalMultipole": "jaxcab.mass.multipoles",
    "NFW": "jaxcab.mass.nfw",
    "Shear": "jaxcab.mass.shear",
    "ConvergenceSheet": "jaxcab.mass.sheet",
    "SIE": "jaxcab.mass.sie",
    "SIS": "jaxcab.mass.sis",
    # quantities of any lens; the lens equation
    **dict.fromkeys(("CurvedArcQuantities", "cab_from_lens", "convergence",
                     "curved_arc_quantities", "finite_source_magnification", "hessian",
                     "jacobian", "magnification", "ray_shoot", "shear"), "jaxcab.lensing"),
    **dict.fromkeys(("Curves", "Images", "caustics", "critical_curves", "point_in_caustic",
                     "solve_lens_equation"), "jaxcab.solve"),
    # the instrument
    **dict.fromkeys(("Cutout", "make_cutouts"), "jaxcab.imaging.cutouts"),
    "PixelGrid": "jaxcab.imaging.grid",
    **dict.fromkeys(("NoiseModel", "add_noise", "resample_residuals"), "jaxcab.imaging.noise"),
    "PixelPSF": "jaxcab.imaging.pixel_psf",
    "GaussianPSF": "jaxcab.imaging.psf",
    # light profiles
    **dict.fromkeys(("CompositeLight", "LightProfile"), "jaxcab.light.base"),
    "PointSources": "jaxcab.light.point_source",
    "Sersic": "jaxcab.light.sersic",
    "Shapelets": "jaxcab.light.shapelets",
    "Uniform": "jaxcab.light.uniform",
    # the forward model and the likelihood
    **dict.fromkeys(("SimulatedImage", "simulate_image"), "jaxcab.likelihood.simulate"),
    **dict.fromkeys(("CutoutProblem", "LikelihoodResult", "PerCutout", "log_likelihood",
                     "make_data", "make_problem", "per_cutout"), "jaxcab.likelihood"),
    # what the fits consume
    **dict.fromkeys(("Mock", "make_mock"), "jaxcab.mocks"),
    **dict.fromkeys(("Observation", "make_observation"), "jaxcab.observation"),
    # the fits and their results
    **dict.fromkeys(("CABResult", "FitResult", "Prediction", "fit_cab", "fit_macromodel",
                     "predict_flux_ratios"), "jaxcab.fit"),
    **dict.fromkeys(("Forecast", "fisher_forecast"), "jaxcab.fit.fisher"),
    **dict.fromkeys(("NUTSOptions", "Posterior", "sample_posterior"), "jaxcab.fit.sample"),
    # the CAB's own systematic error (a campaign of high-SNR mocks)
    **dict.fromkeys(("Calibration", "calibrate_systematics"), "jaxcab.campaign.calibrate"),
    # process settings
    "enable_compilation_cache": "jaxcab._runtime",
}

# sub-packages and modules reachable as attributes after a bare ``import jaxcab``
_SUBMODULES = frozenset((
    "campaign", "cli", "cosmology", "demo", "fit", "imaging", "io", "lensing", "light",
    "likelihood", "mass", "mocks", "observation", "plots", "report", "solve", "stats",
))

__all__ = sorted((*_EXPORTS, "stats"))


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, _SUBMODULES)
