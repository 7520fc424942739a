"""The paper's robustness test of a CAB prediction against the cutout size (Appendix
App:cutout): "a reasonable test would also be to vary the cutout size and check whether the
CAB prediction is robust to this change".

The CAB deflector extrapolates the local lensing properties over the cutout; the further the
pixels from the arc's centre, the larger the systematic error, most of all for images near a
critical curve (extreme cusps and folds). :func:`cab_cutout_check` fits the same data with
cutouts of several default sizes (:func:`with_cutout_size`, the same placement rules as the
mocks: :func:`~jaxcab.imaging.cutouts.make_cutouts`) and reports how far the predictions move
between sizes in units of their combined sigma.


Measurements: ``examples/results/README.md`` §12.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from jaxcab.fit._inputs import with_cutout_size
from jaxcab.fit.checks.robustness import RobustnessCheck, cab_robustness_check
from jaxcab.mocks import Mock
from jaxcab.observation import Observation
from jaxcab.stats import DEFAULT_SIGMA_S

__all__ = ["CutoutCheck", "cab_cutout_check", "with_cutout_size"]


@dataclasses.dataclass(frozen=True)
class CutoutCheck(RobustnessCheck):
    """A :class:`~jaxcab.fit.checks.robustness.RobustnessCheck` whose variants are cutout sizes:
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
    :func:`~jaxcab.fit.checks.robustness.cab_robustness_check` with cutout-size variants only."""
    sizes = tuple(int(s) for s in sizes)
    if len(set(sizes)) < 2 or len(set(sizes)) != len(sizes):
        raise ValueError(f"give at least two distinct cutout sizes, got {sizes}")
    check = cab_robustness_check(
        mock_or_data, {f"{size} px": {"cutout_size": size} for size in sizes}, n_realizations,
        init, seed, min_size=min_size, sigma_s=sigma_s, c=c, log=log, **fit_cab_options)
    return CutoutCheck(**{f.name: getattr(check, f.name)
                          for f in dataclasses.fields(RobustnessCheck)}, sizes=sizes)
