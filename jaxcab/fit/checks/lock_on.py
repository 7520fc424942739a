"""Has a profile centre locked onto a likelihood sample? A Sérsic (n > 1) evaluated exactly at
its centre has a cusp whose gradient diverges, so a fit without a soft core (``sersic_core``)
can stop with the centre on a sample point: the source's centre on a traced ray, the lens
light's on a sub-pixel centre. Distances of ~1e-12 arcsec say it did; converged fits sit at
~1e-3 (real quads, ``examples/results/real_quads/cab_convergence_probe.txt``)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from jaxcab.likelihood.design import ray_shoot_cutouts
from jaxcab.likelihood.problem import CutoutProblem


@dataclasses.dataclass(frozen=True)
class SampleDistances:
    """``source``: the source centre's distance from the nearest traced ray (arcsec, source
    plane); ``lens_light``: the lens light's (shared) centre's from the nearest sub-pixel
    centre (arcsec; NaN without lens light)."""

    source: float
    lens_light: float


def sample_distances(setup, problem: CutoutProblem, params: dict) -> SampleDistances:
    """The :class:`SampleDistances` of one fit (``setup``: a macromodel or CAB set-up,
    ``params`` its constrained parameters of one realisation) on ``problem``'s samples."""
    p = {k: jnp.asarray(v) for k, v in params.items()}
    bx, by = ray_shoot_cutouts(setup.lens(p), problem.x, problem.y)
    sx, sy = np.asarray(p["source_center"], float)
    d_src = float(np.min(np.hypot(np.asarray(bx) - sx, np.asarray(by) - sy)))
    d_ll = float("nan")
    if "lens_light_center" in p:
        cx, cy = np.asarray(p["lens_light_center"], float)
        d_ll = float(np.min(np.hypot(np.asarray(problem.x) - cx, np.asarray(problem.y) - cy)))
    return SampleDistances(d_src, d_ll)
