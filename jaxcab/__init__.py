"""jaxcab: JAX-native, differentiable strong-lens modelling of quads with Curved Arc Basis models.

Importing jaxcab switches JAX to float64. The public API is re-exported here.
"""

import jax

jax.config.update("jax_enable_x64", True)

from jaxcab import stats  # noqa: E402
from jaxcab.fit.fisher import Forecast, fisher_forecast  # noqa: E402
from jaxcab.fit.results import CABResult, FitResult, fit_cab, fit_macromodel  # noqa: E402
from jaxcab.imaging.cutouts import Cutout, make_cutouts  # noqa: E402
from jaxcab.imaging.grid import PixelGrid  # noqa: E402
from jaxcab.imaging.noise import NoiseModel, add_noise, resample_residuals  # noqa: E402
from jaxcab.imaging.pixel_psf import PixelPSF  # noqa: E402
from jaxcab.imaging.psf import GaussianPSF  # noqa: E402
from jaxcab.imaging.simulate import SimulatedImage, simulate_image  # noqa: E402
from jaxcab.lensing import (  # noqa: E402
    CurvedArcQuantities,
    convergence,
    curved_arc_quantities,
    finite_source_magnification,
    hessian,
    jacobian,
    magnification,
    ray_shoot,
    shear,
)
from jaxcab.light.base import CompositeLight, LightProfile  # noqa: E402
from jaxcab.light.point_source import PointSources  # noqa: E402
from jaxcab.light.sersic import Sersic  # noqa: E402
from jaxcab.light.shapelets import Shapelets  # noqa: E402
from jaxcab.likelihood import (  # noqa: E402
    CutoutProblem,
    LikelihoodResult,
    PerCutout,
    log_likelihood,
    make_data,
    make_problem,
    per_cutout,
)
from jaxcab.mass.base import CompositeLens, LensProfile, StackedLens, stack  # noqa: E402
from jaxcab.mass.curved_arc import CurvedArcSIE, CurvedArcSIS  # noqa: E402
from jaxcab.mass.epl import EPL  # noqa: E402
from jaxcab.mass.multipoles import EllipticalMultipole  # noqa: E402
from jaxcab.mass.nfw import NFW  # noqa: E402
from jaxcab.mass.shear import Shear  # noqa: E402
from jaxcab.mass.sheet import ConvergenceSheet  # noqa: E402
from jaxcab.mass.sie import SIE  # noqa: E402
from jaxcab.mass.sis import SIS  # noqa: E402
from jaxcab.solve import (  # noqa: E402
    Curves,
    Images,
    caustics,
    critical_curves,
    point_in_caustic,
    solve_lens_equation,
)

__version__ = "0.1.0"

__all__ = [
    "CABResult", "CutoutProblem", "Forecast", "fisher_forecast", "FitResult", "LikelihoodResult",
    "PerCutout", "PixelPSF",
    "SimulatedImage", "fit_cab", "fit_macromodel", "log_likelihood", "make_data", "make_problem",
    "per_cutout", "simulate_image", "stats",
    "EPL", "NFW", "SIE", "SIS", "CompositeLens", "CompositeLight", "ConvergenceSheet",
    "CurvedArcQuantities", "CurvedArcSIE", "CurvedArcSIS", "Curves", "Cutout",
    "EllipticalMultipole", "GaussianPSF", "Images", "LensProfile", "LightProfile", "NoiseModel",
    "PixelGrid", "PointSources", "Sersic", "Shapelets", "Shear", "StackedLens", "add_noise",
    "caustics", "convergence", "critical_curves", "curved_arc_quantities",
    "finite_source_magnification", "hessian", "jacobian", "magnification", "make_cutouts",
    "point_in_caustic", "ray_shoot", "resample_residuals", "shear", "solve_lens_equation", "stack",
]
