"""The cutout imaging likelihood: per-cutout lenses, one shared source, linear amplitudes solved.

- ``problem``: :func:`make_problem` -> :class:`CutoutProblem` (static geometry, built once),
  :func:`make_data` -> :class:`CutoutData` (one data stack or a batch of realisations),
  :class:`PerCutout` / :func:`per_cutout` (one lens per cutout, the CAB set-up).
- ``design``: the design matrix (lensed, blurred source basis; point sources), model cutouts.
- ``lens_light``: :class:`SourceAndLensLight`, the unlensed deflector light solved with the
  source (pass it as ``source_light``).
- ``linear``: Jacobi-scaled, ridge-regularised Cholesky weighted least squares.
- ``positions``: the image-position term (images map back to one source position).
- ``imaging``: :func:`log_likelihood`, the entry point, -> :class:`LikelihoodResult`.
- ``simulate``: the full-frame forward model of mocks: ``simulate_image`` ->
  ``SimulatedImage``, ``render_arc`` (the lensed source alone).

Typical use (CAB set-up)::

    problem = make_problem(frame, cutouts, psf, supersampling=3)   # GaussianPSF or PixelPSF
    data = make_data(problem, sim.data, noise)          # (n_real, ny, nx) also works
    lens = PerCutout(CurvedArcSIE(x0, y0, ...))         # fields of shape (4,)
    res = log_likelihood(problem, data, lens, Sersic(...) + Shapelets(5, beta),
                         PointSources(x, y, amp), positions=ImagePositions(0.004))
"""

from jaxcab.likelihood.design import (
    design_matrix,
    n_linear,
    ray_shoot_cutouts,
    render_cutouts,
    with_amplitudes,
)
from jaxcab.likelihood.frame import frame_log_likelihood, frame_model
from jaxcab.likelihood.imaging import DEFAULT_COND_MAX, LikelihoodResult, log_likelihood
from jaxcab.likelihood.lens_light import SourceAndLensLight
from jaxcab.likelihood.linear import (
    DEFAULT_DEGENERATE_TOL,
    DEFAULT_RIDGE,
    LinearSolution,
    solve_weighted,
)
from jaxcab.likelihood.positions import (
    DEFAULT_SIGMA_ASTRO,
    ImagePositions,
    image_position_chi2,
    image_position_residuals,
    source_positions,
)
from jaxcab.likelihood.problem import (
    CutoutData,
    CutoutProblem,
    PerCutout,
    exclude_pixels,
    make_data,
    make_problem,
    per_cutout,
    problem_for,
)

__all__ = [
    "DEFAULT_COND_MAX",
    "DEFAULT_DEGENERATE_TOL",
    "DEFAULT_RIDGE",
    "DEFAULT_SIGMA_ASTRO",
    "CutoutData",
    "CutoutProblem",
    "exclude_pixels",
    "frame_log_likelihood",
    "frame_model",
    "ImagePositions",
    "LikelihoodResult",
    "LinearSolution",
    "PerCutout",
    "SourceAndLensLight",
    "design_matrix",
    "image_position_chi2",
    "image_position_residuals",
    "log_likelihood",
    "make_data",
    "make_problem",
    "problem_for",
    "n_linear",
    "per_cutout",
    "ray_shoot_cutouts",
    "render_cutouts",
    "solve_weighted",
    "source_positions",
    "with_amplitudes",
]
