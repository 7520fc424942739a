"""The far side of a critical curve: cutout pixels that a CAB model should not be asked to fit.

A CAB model extrapolates the lensing field around its image (paper §2.3). Near a critical curve
(|lambda_tan| >> 1: cusps, folds) a 2" cutout also holds the arc *beyond* the curve, where
the magnification has the other sign: light of the neighbouring, merging image, whose position
and stretch the CAB's one SIE + MST places only roughly. Fitting those pixels pulls the CAB
quantities at the image away from their values (``examples/results/README.md`` §10, §12).

:func:`far_side_mask` marks, in each cutout ``k``, the pixels where ``det A`` of a reference
lens has the opposite sign to its sign at image ``k``. The reference is the lens the CAB starts
from: the macromodel fit on real data (its critical curves are where a smooth model puts them),
the true lens on a mock. ``fit_cab(..., exclude="far_side")`` builds it and leaves those pixels
out of the likelihood (:func:`~jaxcab.likelihood.exclude_pixels`). This is not in the paper; it
is off by default.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Bool, Float

from jaxcab.imaging.cutouts import Cutout
from jaxcab.imaging.grid import PixelGrid
from jaxcab.lensing import magnification
from jaxcab.mass.base import LensProfile


def far_side_mask(
    frame: PixelGrid,
    cutouts: Sequence[Cutout],
    lens: LensProfile,
    x_images: Float[ArrayLike, " n"],
    y_images: Float[ArrayLike, " n"],
) -> Bool[np.ndarray, "ny nx"]:
    """Frame mask, True on the pixels of cutout ``k`` where the magnification of ``lens`` has
    the opposite sign to its sign at image ``k`` (``x_images``, ``y_images`` in arcsec, one per
    cutout, in order). Pixels outside the cutouts are False. ``ValueError`` if the counts
    differ or the magnification at an image is not finite and non-zero."""
    x_img = np.asarray(x_images, dtype=float).ravel()
    y_img = np.asarray(y_images, dtype=float).ravel()
    if not len(x_img) == len(y_img) == len(cutouts):
        raise ValueError(f"need one image per cutout: {len(cutouts)} cutouts, "
                         f"{len(x_img)} x and {len(y_img)} y positions")
    mu_img = np.asarray(magnification(lens, jnp.asarray(x_img), jnp.asarray(y_img)))
    if not np.all(np.isfinite(mu_img) & (mu_img != 0)):
        raise ValueError(f"the reference lens's magnification at the images is {mu_img}: no "
                         "parity to compare with")
    xs, ys = (np.asarray(a) for a in frame.coordinates())
    out = np.zeros(frame.shape, dtype=bool)
    for k, c in enumerate(cutouts):
        mu = np.asarray(magnification(lens, jnp.asarray(xs[c.rows, c.cols]),
                                      jnp.asarray(ys[c.rows, c.cols])))
        out[c.rows, c.cols] = np.sign(mu) != np.sign(mu_img[k])
    return out
