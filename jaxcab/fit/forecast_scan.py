"""Forecast curves: the Fisher sigma(F_ij) of :func:`~jaxcab.fit.fisher.fisher_forecast`
against the arc brightness (arc SNR, P_min) and the instrument / set-up (cutout size, PSF
width, pixel size, shapelet order n_max), always at the true parameters of a mock.

- :func:`scan_brightness`: one mock, the host's light scaled by factors ``a`` (the data are
  the noiseless ``point_source_model + a * arc_model``; the amplitudes are re-solved, the
  nonlinear parameters stay at the truth: no fit). Every point has the same shapes, so the
  compiled Fisher (:func:`~jaxcab.fit.fisher.fisher_information`) is reused: one compile
  for the whole scan. Targets in P_min are turned into factors by
  :func:`~jaxcab.mocks.information.amplitude_for_p_min`.
- :func:`scan_setting`: one new mock per value of a :func:`~jaxcab.mocks.make_mock` override
  (``cutout_size``, ``psf_sigma``, ``pixel_scale``, ...; same seed, so the same lens and
  source), or of the model's ``n_max`` (same mock). By default (``hold="amplitude"``) the
  host keeps the surface brightness of the first value's mock (``make_mock`` retunes it to
  the requested P_min for each setting; ``hold="p_min"`` keeps that instead): the curves
  then say what a larger cutout or a sharper PSF buys for the same lens and source.
  A new shape compiles once (tens of seconds on CPU); repeated shapes reuse it.

Each point records the arc SNR and P_min (paper Appendix A) of its data, so any scan can be
plotted against them (:mod:`jaxcab.plots.forecast`). Long scans log one line per point and
keep the finished points if interrupted (``ScanResult`` of the points done, ``complete``
False).
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from jaxcab.fit.fisher import Forecast, _setup_and_params, fisher_forecast, resolve_method
from jaxcab.likelihood.problem import make_data, problem_for
from jaxcab.mocks.information import (
    amplitude_for_p_min,
    p_min_of_amplitude,
    reference_precision,
    snr_arc,
)
from jaxcab.stats import PAIR_LABELS

logger = logging.getLogger(__name__)

#: the make_mock overrides a scan may vary, and the model setting
MOCK_SETTINGS = ("cutout_size", "psf_sigma", "pixel_scale", "n_pix", "supersampling",
                 "sigma_bkg", "t_exp", "source_size_scale", "theta_E")
MODEL_SETTINGS = ("n_max",)
HOLDS = ("amplitude", "p_min")


@dataclasses.dataclass(frozen=True, eq=False)
class ScanResult:
    """A forecast curve: ``sigma`` (k, 6) Fisher sigma(F_ij) at the ``k`` values ``values``
    of ``name`` (``"brightness"``: the factor on the host light); per point the data's
    ``snr_arc`` (k,) and ``p_min`` (k,), the ``forecasts``; ``method``; ``complete``
    (False if interrupted: the finished points only); ``wall_s`` (k,) per point."""

    name: str
    values: np.ndarray
    sigma: np.ndarray
    snr_arc: np.ndarray
    p_min: np.ndarray
    forecasts: tuple[Forecast, ...]
    method: str
    wall_s: np.ndarray
    complete: bool = True
    labels: tuple[str, ...] = PAIR_LABELS

    def x(self, axis: str = "value") -> np.ndarray:
        """The abscissa: ``"value"``, ``"snr_arc"`` or ``"p_min"``."""
        if axis not in ("value", "snr_arc", "p_min"):
            raise ValueError(f"axis must be 'value', 'snr_arc' or 'p_min', got {axis!r}")
        return {"value": self.values, "snr_arc": self.snr_arc, "p_min": self.p_min}[axis]


def _arcs(mock, scale: float = 1.0):
    """The :class:`~jaxcab.mocks.information.ArcCutout` of each cutout, the arc light times
    ``scale`` (as make_mock builds them)."""
    from jaxcab.mocks.information import ArcCutout

    t = mock.truth
    cab = t.curved_arc
    out = []
    for k, c in enumerate(mock.cutouts):
        gx, gy = c.grid(mock.frame).coordinates()
        out.append(ArcCutout(
            x=np.asarray(gx), y=np.asarray(gy),
            s_arc=scale * np.asarray(c.extract(mock.arc_model)),
            s_fixed=np.asarray(c.extract(mock.point_source_model)),
            cab=type(cab)(*(np.asarray(v)[k] for v in cab)),
            image_xy=(float(t.x_images[k]), float(t.y_images[k])),
        ))
    return out


def _delta_ref(mock) -> float:
    return reference_precision(mock.frame.pixel_scale, float(mock.psf.sigma))


def data_quality(mock, scale: float = 1.0) -> tuple[float, float]:
    """``(SNR_arc, P_min)`` of the mock's noiseless model with the host light times
    ``scale`` (paper Appendix A; over the whole frame, and per cutout, as make_mock)."""
    arc = scale * np.asarray(mock.arc_model)
    snr = float(snr_arc(arc, arc + np.asarray(mock.point_source_model), mock.noise))
    pm = p_min_of_amplitude(scale, _arcs(mock), _delta_ref(mock), mock.noise)
    return snr, float(pm)


def _forecast_scaled(mock, setup_params, method, scale, forecast_kw, problem=None):
    problem = problem if problem is not None else problem_for(mock)
    image = np.asarray(mock.point_source_model) + scale * np.asarray(mock.arc_model)
    data = make_data(problem, image, mock.noise)
    return fisher_forecast((problem, data), setup_params, method, **forecast_kw)


def _collect(name, values, method, points, complete):
    k = len(points)
    return ScanResult(
        name=name, values=np.asarray(values, dtype=float)[:k],
        sigma=np.array([p[0].sigma for p in points]).reshape(k, 6),
        snr_arc=np.array([p[1] for p in points]), p_min=np.array([p[2] for p in points]),
        forecasts=tuple(p[0] for p in points), method=method,
        wall_s=np.array([p[3] for p in points]), complete=complete,
    )


def _run(name, values, method, point_fn):
    points = []
    try:
        for i, val in enumerate(values):
            t0 = time.perf_counter()
            fc, snr, pm = point_fn(val)
            points.append((fc, snr, pm, time.perf_counter() - t0))
            logger.info("scan %s (%s) %d/%d: %s = %.4g, SNR_arc %.0f, P_min %.0f, "
                        "max sigma %.4f, %.1f s", name, method, i + 1, len(values), name,
                        val, snr, pm, fc.sigma.max(), points[-1][3])
    except KeyboardInterrupt:
        logger.warning("scan %s interrupted after %d of %d points", name, len(points),
                       len(values))
        return _collect(name, values, method, points, complete=False)
    return _collect(name, values, method, points, complete=True)


def scan_brightness(
    mock,
    scales: Sequence[float] | None = None,
    method: str = "cab",
    *,
    p_min: Sequence[float] | None = None,
    **forecast_kw: Any,
) -> ScanResult:
    """sigma(F_ij) against the host brightness of one mock (module docstring): the host
    light times each of ``scales`` (> 0), or scaled to each target ``p_min``; exactly one
    of the two. ``forecast_kw`` go to :func:`~jaxcab.fit.fisher.fisher_forecast`. One
    compile for the whole scan. ``values`` of the result: the factors."""
    method = resolve_method(method, "truth", forecast_kw.get("model"), stacklevel=2)
    if (scales is None) == (p_min is None):
        raise ValueError("give exactly one of scales and p_min")
    if p_min is not None:
        targets = np.asarray(p_min, dtype=float)
        if targets.ndim != 1 or not np.all(np.isfinite(targets) & (targets > 0)):
            raise ValueError(f"p_min must be a 1-D sequence of finite values > 0, got {p_min}")
        arcs, dref = _arcs(mock), _delta_ref(mock)
        scales = [amplitude_for_p_min(float(p), arcs, dref, mock.noise) for p in targets]
    scales = np.asarray(scales, dtype=float)
    if scales.ndim != 1 or scales.size == 0 or not np.all(np.isfinite(scales) & (scales > 0)):
        raise ValueError(f"scales must be a non-empty 1-D sequence of finite values > 0, "
                         f"got {scales}")
    setup_params = _setup_and_params(mock, "truth", method, forecast_kw.pop("model", None))
    problem = problem_for(mock)

    def point(a):
        fc = _forecast_scaled(mock, setup_params, method, float(a), forecast_kw, problem)
        return (fc, *data_quality(mock, float(a)))

    return _run("brightness", scales, method, point)


def scan_setting(
    name: str,
    values: Sequence[Any],
    method: str = "cab",
    *,
    mock_kwargs: Mapping[str, Any] | None = None,
    hold: str = "amplitude",
    amplitude: float | None = None,
    **forecast_kw: Any,
) -> ScanResult:
    """sigma(F_ij) against one setting: a :func:`~jaxcab.mocks.make_mock` override in
    :data:`MOCK_SETTINGS` (a new mock per value, built from ``mock_kwargs``: ``case``,
    ``configuration``, ``p_min``, ``seed``, ``source`` and other overrides) or ``"n_max"``
    (the model's shapelet order, on the one mock). ``hold``: ``"amplitude"`` (the host's
    brightness of the first value's mock for every value) or ``"p_min"`` (each mock as
    make_mock tuned it); ``amplitude``: the host amplitude to hold instead of the first
    mock's (``mock.truth.source.amp``, e.g. to merge scans). ``forecast_kw`` go to
    :func:`~jaxcab.fit.fisher.fisher_forecast`."""
    method = resolve_method(method, "truth", stacklevel=2)
    if name not in MOCK_SETTINGS + MODEL_SETTINGS:
        raise ValueError(f"name must be one of {MOCK_SETTINGS + MODEL_SETTINGS}, got {name!r}")
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    values = list(values)
    if not values:
        raise ValueError("values must not be empty")
    from jaxcab.mocks.make import make_mock

    kw = dict(mock_kwargs or {})
    if name in kw:
        raise ValueError(f"{name!r} is the scanned setting: leave it out of mock_kwargs")
    if "model" in forecast_kw:
        raise ValueError("scan_setting builds the model of each point: no model= here")
    make_args = {k: kw.pop(k) for k in ("case", "configuration", "p_min", "seed")
                 if k in kw}

    if name == "n_max":
        mock = make_mock(**make_args, **kw)
        problem = problem_for(mock)
        setup, params = _setup_and_params(mock, "truth", method, None)
        quality = data_quality(mock)

        def point(n_max):
            if not (isinstance(n_max, int | np.integer) and n_max >= 0):
                raise ValueError(f"n_max values must be integers >= 0, got {n_max!r}")
            model = dataclasses.replace(setup, n_max=int(n_max))
            fc = _forecast_scaled(mock, (model, params), method, 1.0, forecast_kw, problem)
            return (fc, *quality)

        return _run(name, values, method, point)

    ref_amp = [] if amplitude is None else [float(amplitude)]

    def point(val):
        mock = make_mock(**make_args, **kw, **{name: val})
        scale = 1.0
        if hold == "amplitude":
            amp = float(mock.truth.source.amp)
            if not ref_amp:
                ref_amp.append(amp)
            scale = ref_amp[0] / amp
        setup_params = _setup_and_params(mock, "truth", method, None)
        fc = _forecast_scaled(mock, setup_params, method, scale, forecast_kw)
        return (fc, *data_quality(mock, scale))

    return _run(name, values, method, point)
