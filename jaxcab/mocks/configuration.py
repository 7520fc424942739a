"""Quad image configurations (cross / cusp / fold) and source positions inside the caustic.

The rule (:func:`classify_configuration`). Sort the four images by polar angle around the
lens centre; the four angular gaps g_1..g_4 between consecutive images (cyclically) sum to
2 pi. Then

- **cusp** if three consecutive images lie within ``cusp_max_span`` = 90 degrees, i.e. the
  smallest sum of two adjacent gaps is <= pi / 2 (a source near a cusp of the caustic gives a
  bunched triplet, the middle image between the two others);
- else **fold** if the closest pair is much closer than the next one: the smallest gap is
  <= ``fold_max_ratio`` = 0.5 times the second smallest (a source near a fold gives one close
  pair of merging images);
- else **cross**.

This is the angular counterpart of the image sets used by Keeton, Gaudi & Petters: the
triplet of R_cusp (2003, ApJ 598, 138), characterised by its opening angle seen from the lens
centre, and the close pair of R_fold (2005, ApJ 635, 35), by its separation relative to the
others. Only gaps enter, so the label does not depend on the order in which the images are
given, nor on the lens's size or orientation.

Calibration (measured on four EPL + shear lenses of Table tab:mock_params, sources moved
along the ray from the centre to a cusp or to a fold point of the tangential caustic): the
label turns to cusp at 60-85% of the way to the cusp, to fold at 65-80% of the way to the
fold; a source at the centre gives four gaps of ~90 degrees (span 180, ratio ~1). Sources
uniform in the caustic of six such lenses (48 draws) gave 63% cross, 29% fold, 8% cusp.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from jaxcab.mass.base import LensProfile
from jaxcab.mocks.lens_sampling import as_rng
from jaxcab.solve import Images, caustics, lens_center, point_in_caustic, solve_lens_equation

CONFIGURATIONS = ("cross", "cusp", "fold")
CUSP_MAX_SPAN = math.pi / 2
"""Largest angle (rad) spanned by three consecutive images of a cusp."""
FOLD_MAX_RATIO = 0.5
"""Largest ratio smallest gap / second smallest gap of a fold."""
MIN_MAGNIFICATION = 0.1
"""Images fainter than this (|mu|) are not counted (e.g. the faint central image of an EPL
with t < 1)."""


def angular_gaps(x_images, y_images, center: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The angular gaps (rad, sum 2 pi) between consecutive images sorted by polar angle
    around ``center``, starting after the image of smallest angle in [0, 2 pi)."""
    x = np.asarray(x_images, dtype=float).ravel()
    y = np.asarray(y_images, dtype=float).ravel()
    if x.shape != y.shape or x.size < 2:
        raise ValueError(f"need >= 2 images of equal-length x, y, got {x.shape}, {y.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("image positions must be finite")
    ang = np.sort(np.mod(np.arctan2(y - center[1], x - center[0]), 2.0 * np.pi))
    return np.diff(np.concatenate([ang, ang[:1] + 2.0 * np.pi]))


def classify_configuration(
    x_images,
    y_images,
    center: tuple[float, float] = (0.0, 0.0),
    *,
    cusp_max_span: float = CUSP_MAX_SPAN,
    fold_max_ratio: float = FOLD_MAX_RATIO,
) -> str:
    """``"cross"``, ``"cusp"`` or ``"fold"`` for the four images at (``x_images``,
    ``y_images``) (arcsec) of a lens centred on ``center``; see the module docstring."""
    gaps = angular_gaps(x_images, y_images, center)
    if gaps.size != 4:
        raise ValueError(f"classify_configuration needs exactly 4 images, got {gaps.size}")
    span = np.min(gaps + np.roll(gaps, -1))
    if span <= cusp_max_span:
        return "cusp"
    g = np.sort(gaps)
    if g[0] <= fold_max_ratio * g[1]:
        return "fold"
    return "cross"


@dataclasses.dataclass(frozen=True, eq=False)
class CausticSample:
    """A source position (``beta_x``, ``beta_y``, arcsec) with its four ``images``, their
    ``configuration`` label and the number of source positions tried inside the caustic."""

    beta_x: float
    beta_y: float
    images: Images
    configuration: str
    n_tries: int


def sample_source_in_caustic(
    lens: LensProfile,
    seed: np.random.Generator | int | None = None,
    configuration: str | None = None,
    max_tries: int = 300,
    *,
    min_magnification: float = MIN_MAGNIFICATION,
    caustic_kwargs: dict | None = None,
    solve_kwargs: dict | None = None,
) -> CausticSample:
    """A source position uniform inside the tangential caustic of ``lens`` giving exactly four
    images (two of each parity, |mu| >= ``min_magnification``), of the requested
    ``configuration`` if one is given.

    Method: candidates uniform in the bounding box of the tangential caustic(s)
    (:func:`jaxcab.solve.caustics`), kept if inside one of them
    (:func:`~jaxcab.solve.point_in_caustic`); each kept candidate is solved
    (:func:`~jaxcab.solve.solve_lens_equation`) and accepted if it has four images and, when
    asked, the configuration label. Accepted positions are therefore uniform over the part of
    the caustic that gives a quad of that label. ``max_tries`` bounds the number of
    candidates solved; ``RuntimeError`` if none is accepted by then.
    """
    if configuration is not None and configuration not in CONFIGURATIONS:
        raise ValueError(
            f"configuration must be one of {CONFIGURATIONS} or None, got {configuration!r}"
        )
    if not (isinstance(max_tries, int | np.integer) and max_tries >= 1):
        raise ValueError(f"max_tries must be an integer >= 1, got {max_tries!r}")
    rng = as_rng(seed)
    curves = [c for c in caustics(lens, **(caustic_kwargs or {})).tangential if len(c) >= 3]
    if not curves:
        raise ValueError("the lens has no tangential caustic in the search region")
    pts = np.concatenate(curves)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = lens_center(lens)
    solved = 0
    draws = 0
    max_draws = 10_000 * max_tries
    while solved < max_tries and draws < max_draws:
        draws += 1
        bx, by = rng.uniform(lo, hi)
        if not any(bool(point_in_caustic(c, bx, by)) for c in curves):
            continue
        solved += 1
        images = solve_lens_equation(
            lens, bx, by, min_magnification=min_magnification, **(solve_kwargs or {})
        )
        if len(images) != 4 or int(np.sum(images.parity > 0)) != 2:
            continue
        label = classify_configuration(images.x, images.y, center)
        if configuration is None or label == configuration:
            return CausticSample(float(bx), float(by), images, label, solved)
    what = "quad" if configuration is None else f"{configuration} quad"
    raise RuntimeError(
        f"sample_source_in_caustic: no {what} after {solved} source positions inside the "
        f"caustic (max_tries={max_tries}); raise max_tries or relax the configuration"
    )
