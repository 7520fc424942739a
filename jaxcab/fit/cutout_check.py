"""The paper's robustness test of a CAB prediction against the cutout size (Appendix
App:cutout): "a reasonable test would also be to vary the cutout size and check whether the
CAB prediction is robust to this change".

The CAB deflector extrapolates the local lensing properties over the cutout; the further the
pixels from the arc's centre, the larger the systematic error, most of all for images near a
critical curve (extreme cusps and folds). :func:`cab_cutout_check` fits the same data with
cutouts of several default sizes (:func:`with_cutout_size`, the same placement rules as the
mocks: :func:`~jaxcab.imaging.cutouts.make_cutouts`) and reports how far the predictions move
between sizes in units of their combined sigma.

Measured on a noiseless full-size cusp mock with multipoles (|lambda_tan| up to 40, the
9-mock multipole suite at 0.05" pixels): the CAB optimum is off the truth by 0.42 in F13 with
2" (40-pixel) cutouts, 0.30 with 30 pixels and 0.12 with 24 pixels, while fitting the data
(chi² ~28, 14 and 6 on 6400, 3600 and 2304 noiseless pixels). On its noisy data (SNR_arc 110,
30 realisations) the check does not flag it: the predictions at 40 / 30 / 24 px are 7.0 / 2.8 /
1.5 sigma from the truth (|Delta F| 0.43 / 0.41 / 0.39, sigma growing from 0.07 to 0.28 as the
cutouts shrink), and move between sizes by at most 1.4 combined sigma. A small shift is
therefore no proof of robustness at this SNR.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from jaxcab._checks import is_int
from jaxcab.fit.robustness import RobustnessCheck, cab_robustness_check
from jaxcab.fit.sample import DEFAULT_SIGMA_S
from jaxcab.imaging.cutouts import make_cutouts
from jaxcab.mocks import Mock
from jaxcab.observation import Observation


def with_cutout_size(mock_or_data: Mock | Observation, size: int,
                     min_size: int = 10) -> Mock | Observation:
    """A copy of a :class:`Mock` (cutouts around the true images, its nominal
    ``settings["cutout_size"]`` updated) or an :class:`Observation` (around its image
    positions) with cutouts remade at the default side ``size`` pixels (shrunk towards
    ``min_size`` where they would overlap). Data, noise and truth are unchanged."""
    if not is_int(size) or size < min_size:
        raise ValueError(f"cutout size must be an integer >= min_size = {min_size}, got "
                         f"{size!r}")
    if isinstance(mock_or_data, Mock):
        t = mock_or_data.truth
        cuts = make_cutouts(mock_or_data.frame, t.x_images, t.y_images, int(size), min_size)
        settings = {**mock_or_data.settings, "cutout_size": int(size)}
        return dataclasses.replace(mock_or_data, cutouts=cuts, settings=settings)
    if isinstance(mock_or_data, Observation):
        cuts = make_cutouts(mock_or_data.frame, mock_or_data.x_images, mock_or_data.y_images,
                            int(size), min_size)
        return dataclasses.replace(mock_or_data, cutouts=cuts)
    raise ValueError(f"with_cutout_size takes a Mock or an Observation, got "
                     f"{type(mock_or_data).__name__}")


@dataclasses.dataclass(frozen=True)
class CutoutCheck(RobustnessCheck):
    """A :class:`~jaxcab.fit.robustness.RobustnessCheck` whose variants are cutout sizes:
    ``sizes`` (n,) the default cutout sides (pixels), the first the base of ``covariance``;
    ``sigma`` from each result's covariance (NUTS) or, without sampling,
    :meth:`~jaxcab.fit.CABResult.empirical_covariance`."""

    sizes: tuple[int, ...] = ()


def cab_cutout_check(mock_or_data: Mock | Observation, sizes: Sequence[int] = (40, 30),
                     n_realizations: int = 30, init="truth", seed: int = 0, *,
                     min_size: int = 10, sigma_s: float = DEFAULT_SIGMA_S,
                     c: float | None = None, log=print, **fit_cab_options) -> CutoutCheck:
    """:func:`~jaxcab.fit.fit_cab` of ``mock_or_data`` at each default cutout size of
    ``sizes`` (at least two distinct, each >= ``min_size``), same realisations (``seed``),
    same ``init``; returns a :class:`CutoutCheck`. Each size compiles its own fit (other
    shapes). ``log``: a progress line per size (None: silent). The same as
    :func:`~jaxcab.fit.robustness.cab_robustness_check` with cutout-size variants only."""
    sizes = tuple(int(s) for s in sizes)
    if len(set(sizes)) < 2 or len(set(sizes)) != len(sizes):
        raise ValueError(f"give at least two distinct cutout sizes, got {sizes}")
    check = cab_robustness_check(
        mock_or_data, {f"{size} px": {"cutout_size": size} for size in sizes}, n_realizations,
        init, seed, min_size=min_size, sigma_s=sigma_s, c=c, log=log, **fit_cab_options)
    return CutoutCheck(**{f.name: getattr(check, f.name)
                          for f in dataclasses.fields(RobustnessCheck)}, sizes=sizes)
