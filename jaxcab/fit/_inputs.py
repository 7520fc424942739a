"""The door of the fits: a :class:`~jaxcab.mocks.Mock` or an
:class:`~jaxcab.observation.Observation` (+ optional images, exclusion mask) -> the fit's
inputs, prepared once (:func:`fit_inputs`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxcab._checks import is_int
from jaxcab.fit.setups import source_params
from jaxcab.imaging.cutouts import make_cutouts
from jaxcab.likelihood.problem import CutoutData, CutoutProblem, exclude_pixels, make_data
from jaxcab.likelihood.problem import problem_for as _problem_for
from jaxcab.mocks.mock import Mock
from jaxcab.mocks.sources import SersicSourceParams
from jaxcab.observation import Observation


@dataclasses.dataclass(frozen=True, eq=False)
class FitInputs:
    """What every fit works on. ``source``: the Mock or Observation; ``problem``: its
    :class:`CutoutProblem` (with any excluded pixels left out of ``mask``); ``data``: the
    :class:`CutoutData` of the fitted images (batched for a batch), with the observation's
    rms map where it has one; ``x_images``, ``y_images`` (4,): the measured image positions
    (arcsec: an Observation's, a mock's true ones); ``n_excluded``: cutout pixels left out."""

    source: Mock | Observation
    problem: CutoutProblem
    data: CutoutData
    x_images: np.ndarray
    y_images: np.ndarray
    n_excluded: int = 0


def check_source(source) -> Mock | Observation:
    """``source`` itself; ``TypeError`` unless it is a Mock or an Observation,
    ``ValueError`` unless it has 4 cutouts."""
    if not isinstance(source, Mock | Observation):
        raise TypeError(
            "fits take a jaxcab Mock or an Observation (jaxcab.observation: make_observation, "
            f"Observation.from_mock, jaxcab.io.fits.read_observation), got "
            f"{type(source).__name__}")
    if len(source.cutouts) != 4:
        raise ValueError(f"a quad fit needs 4 cutouts, got {len(source.cutouts)}")
    return source


def image_positions(source: Mock | Observation) -> tuple[np.ndarray, np.ndarray]:
    """The measured image positions (arcsec, (4,) each): an Observation's, or the mock's
    true ones."""
    if isinstance(source, Observation):
        return np.asarray(source.x_images), np.asarray(source.y_images)
    return np.asarray(source.truth.x_images), np.asarray(source.truth.y_images)


def _check_signal(data: CutoutData, problem: CutoutProblem) -> None:
    d = np.asarray(data.data)
    pix = d[..., np.asarray(problem.mask)].reshape(-1, int(np.sum(problem.mask)))
    flat = np.ptp(pix, axis=1) == 0
    if np.any(flat):
        which = np.flatnonzero(flat).tolist()
        raise ValueError(f"the images to fit are blank or constant on the cutout pixels "
                         f"(data set(s) {which}): nothing to fit")


def fit_inputs(source, *, images=None, exclude=None, check_signal: bool = True) -> FitInputs:
    """The :class:`FitInputs` of ``source`` (a Mock or an Observation): its data, or
    ``images`` (frames ``(ny, nx)`` or cutout stacks, one or a batch ``(n, ...)``);
    ``exclude``: None or a boolean frame mask ``(ny, nx)`` of pixels left out of the
    likelihood. ``TypeError`` for another source type; ``ValueError`` for bad shapes, and
    (``check_signal``) for images that are blank or constant on the cutout pixels."""
    source = check_source(source)
    problem = _problem_for(source)
    n_excluded = 0
    if exclude is not None:
        n_before = int(np.sum(np.asarray(problem.mask)))
        problem = exclude_pixels(problem, exclude)
        n_excluded = n_before - int(np.sum(np.asarray(problem.mask)))
    images = source.data if images is None else images
    rms = source.noise_map if isinstance(source, Observation) else None
    data = make_data(problem, images, source.noise, noise_map=rms)
    if check_signal:
        _check_signal(data, problem)
    x, y = image_positions(source)
    return FitInputs(source, problem, data, x, y, n_excluded)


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
    raise TypeError(f"with_cutout_size takes a Mock or an Observation, got "
                     f"{type(mock_or_data).__name__}")


def realisation(data: CutoutData, k: int) -> CutoutData:
    """Data set ``k`` of a batched :class:`CutoutData` (itself if not batched)."""
    if not data.batched:
        return data
    fixed = None if data.fixed_variance is None else data.fixed_variance[k]
    return CutoutData(data.data[k], data.solve_variance[k], data.noise, fixed)


def truth_source(mock: Mock, beta_frac: float = 0.5) -> dict:
    """Source entries of a parameter dict from the mock's truth: its Sérsic, or for a
    real-galaxy host a generic Sérsic (R = 0.2", n = 1, q = 0.9) at the host centre; shapelet
    beta = ``beta_frac`` R (arcsec)."""
    s = mock.truth.source
    if isinstance(s, SersicSourceParams):
        return source_params(s.R_sersic, s.n_sersic, s.q, s.phi, s.center_x, s.center_y,
                             beta_frac * s.R_sersic)
    return source_params(0.2, 1.0, 0.9, 0.0, s.center_x, s.center_y, beta_frac * 0.2)


def _problem_and_data(source, images=None):
    """``(source, problem, data)`` of :func:`fit_inputs` (the former adapter's signature)."""
    inp = fit_inputs(source, images=images, check_signal=False)
    return inp.source, inp.problem, inp.data


