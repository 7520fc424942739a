"""Former name of :mod:`jaxcab.fit.setups` (the fit set-ups), kept for its callers."""

from jaxcab.fit.setups import (  # noqa: F401
    CAB_GAUGE_WIDTH,
    MULTIPOLE_ORDERS,
    N_SERSIC_RANGE,
    T_RANGE,
    AbstractSetup,
    CABModel,
    MacroModel,
    build_lens_light,
    build_light,
    build_point_sources,
    build_source,
    cab_magnifications,
    cab_model_from_lens,
    check_n_max,
    lens_light_params,
    macro_params,
    source_params,
    with_lens_light,
)
