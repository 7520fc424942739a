"""Initial guesses of the fits: the lens-light components a fit models, the truth's source,
and the CAB set-up's start (:func:`cab_init`)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from jaxcab.fit._inputs import image_positions as images_of
from jaxcab.fit._inputs import truth_source
from jaxcab.fit.results import FitResult
from jaxcab.fit.setups import (
    SATELLITE_LIGHT_KEYS,
    CABModel,
    cab_model_from_lens,
    with_lens_light,
)
from jaxcab.mocks.mock import Mock

_truth_source = truth_source


def lens_light_components(mock, lens_light="auto", image_positions=None) -> list[dict] | None:
    """The lens-light components a fit models (their values: the initial guess).

    ``"auto"``: a :class:`Mock` made with lens light -> its true components
    (``settings["lens_light"]``); anything else -> none. ``None``, ``False`` or 0: none. An
    integer L >= 1: L generic elliptical Sérsics at the frame origin (the lens centre by
    convention), R_sersic = (0.5, 0.15, 1.5, ...) x the images' mean distance from it, n = 4,
    q = 0.9. A list of dicts (``R_sersic``, ``n_sersic``, ``q``, ``phi``, optional
    ``center_x``, ``center_y`` default 0): as given."""
    if isinstance(lens_light, str):
        if lens_light != "auto":
            raise ValueError(f"lens_light must be 'auto', None, an int or a list of dicts, "
                             f"got {lens_light!r}")
        comps = mock.settings.get("lens_light") if isinstance(mock, Mock) else None
        return [dict(c) for c in comps] if comps else None
    if lens_light is None or lens_light is False or (
            isinstance(lens_light, int | np.integer) and lens_light == 0):
        return None
    if isinstance(lens_light, int | np.integer) and not isinstance(lens_light, bool):
        if lens_light < 0:
            raise ValueError(f"lens_light must be >= 0 components, got {lens_light}")
        x, y = images_of(mock) if image_positions is None else image_positions
        r = float(np.mean(np.hypot(np.asarray(x), np.asarray(y))))
        factors = [0.5, 0.15, 1.5, 0.05, 4.0]
        return [dict(R_sersic=factors[k % 5] * r, n_sersic=4.0, q=0.9, phi=0.0,
                     center_x=0.0, center_y=0.0) for k in range(int(lens_light))]
    if isinstance(lens_light, list | tuple) and lens_light and all(
            isinstance(c, dict) for c in lens_light):
        return [{"center_x": 0.0, "center_y": 0.0, **c} for c in lens_light]
    raise ValueError(f"lens_light must be 'auto', None, an int or a list of dicts, got "
                     f"{lens_light!r}")


def cab_init(mock: Mock, init, lens_light="auto") -> tuple[CABModel, dict]:
    """``(CABModel, params)`` from ``init``: ``"truth"`` (the CAB quantities of the mock's
    smooth lens at the true image positions, the true source), a :class:`FitResult` (of the
    fitted macro lens at the fitted image positions, its source: the paper's advice), or a
    ``(CABModel, params)`` pair given as is. Lens light: a :class:`FitResult` passes on its
    fitted lens light, its satellite's light and its sky level (``lens_light="auto"``; the
    satellite's mass is the CAB's to absorb), and always its Sérsics' soft core; otherwise see
    :func:`lens_light_components`."""
    model, params = _cab_init(mock, init)
    inherit = isinstance(init, FitResult) and lens_light == "auto"
    sat_light = isinstance(init, FitResult) and init.model.satellite_light
    if inherit and init.model.sky:
        model = dataclasses.replace(model, sky=True)
    if isinstance(init, FitResult):
        model = dataclasses.replace(model, sersic_core=init.model.sersic_core)
    if inherit and (init.model.n_lens_light or sat_light):
        ll = {k: jnp.asarray(v) for k, v in init.params.items()
              if k.startswith("lens_light_") or (sat_light and k in SATELLITE_LIGHT_KEYS)}
        core = init.model.satellite_core if sat_light else 0.0
        return dataclasses.replace(model, n_lens_light=init.model.n_lens_light,
                                   satellite_light=sat_light, satellite_core=core), \
            {**params, **ll}
    if isinstance(init, tuple) and lens_light == "auto":
        return model, params
    comps = lens_light_components(mock, lens_light)
    if comps is None:
        return model, params
    return with_lens_light(model, params, comps)


def _start_lens(mock, init):
    """``(lens, x_images, y_images)`` the CAB starts from: the smooth true lens at the true
    images (``init="truth"``) or a macromodel fit's lens at its fitted images; None for a
    ``(CABModel, params)`` start."""
    if isinstance(init, FitResult):
        return init.lens, jnp.asarray(init.params["ps_x"]), jnp.asarray(init.params["ps_y"])
    if isinstance(init, str) and init == "truth":
        return mock.smooth_lens, mock.truth.x_images, mock.truth.y_images
    return None


def _cab_init(mock: Mock, init) -> tuple[CABModel, dict]:
    if isinstance(init, str):
        if init != "truth":
            raise ValueError(f"init must be 'truth', a FitResult or (CABModel, params), "
                             f"got {init!r}")
        m = mock.truth.lens_params.macro
        return cab_model_from_lens(*_start_lens(mock, init), truth_source(mock),
                                   center=(m.center_x, m.center_y))
    if isinstance(init, FitResult):
        p = {k: jnp.asarray(v) for k, v in init.params.items()}
        src = {k: p[k] for k in ("source_center", "R_sersic", "n_sersic", "e_source",
                                 "beta_shapelets")}
        c = p["center_lens"]
        return cab_model_from_lens(*_start_lens(mock, init), src, n_max=init.model.n_max,
                                   center=(float(c[0]), float(c[1])))
    if isinstance(init, tuple) and len(init) == 2 and isinstance(init[0], CABModel):
        return init[0], dict(init[1])
    raise TypeError(f"init must be 'truth', a FitResult or (CABModel, params), got "
                    f"{type(init).__name__}")
