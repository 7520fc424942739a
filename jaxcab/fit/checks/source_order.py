"""The source's shapelet order by the Bayesian information criterion (paper App.
uncertainties: "the number of shapelets can be determined more rigorously by choosing, for
each lens, the n_max value that minimizes the BIC").

:func:`source_order_bic` fits one data set (the observed image by default) at each order and
returns ``BIC = chi² + k ln N``: chi² of the imaging likelihood at the best fit (amplitudes
profiled), ``k`` the non-linear parameters plus the linear amplitudes (Sérsic, shapelets,
point sources, lens light), ``N`` the likelihood pixels.


Measurements: ``examples/results/README.md`` §12.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from jaxcab._checks import is_int
from jaxcab.fit._inputs import fit_inputs
from jaxcab.fit.cab import _excluded, fit_cab
from jaxcab.likelihood import log_likelihood
from jaxcab.likelihood.design import n_linear


@dataclasses.dataclass(frozen=True)
class SourceOrderBIC:
    """``orders`` (n,); ``chi2``, ``n_params`` (non-linear + linear), ``bic`` (n,);
    ``n_pixels`` the likelihood pixels; ``best`` the order of lowest BIC; ``results`` the
    :class:`~jaxcab.fit.CABResult` of each order (one realisation: the data set fitted);
    ``converged`` (n,) bool."""

    orders: tuple[int, ...]
    chi2: np.ndarray
    n_params: np.ndarray
    bic: np.ndarray
    n_pixels: int
    best: int
    results: tuple
    converged: np.ndarray


def source_order_bic(mock_or_data, orders: Sequence[int] = (3, 5, 8, 12), init="truth", *,
                     image=None, exclude=None, seed: int = 0, log=print,
                     **fit_cab_options) -> SourceOrderBIC:
    """CAB fits of one data set (``image``: a frame; default the observed data) at each
    shapelet order of ``orders`` (distinct integers >= 0), from ``init`` (see
    :func:`~jaxcab.fit.fit_cab`), ``exclude`` as there; returns a :class:`SourceOrderBIC`.
    A non-converged order is reported (``converged``) and still ranked."""
    orders = tuple(orders)
    if len(orders) < 2 or len(set(orders)) != len(orders) or not all(
            is_int(o) and o >= 0 for o in orders):
        raise ValueError(f"orders must be at least two distinct integers >= 0, got {orders}")
    img = np.asarray(mock_or_data.data if image is None else image, dtype=float)
    mask = None if exclude is None else _excluded(mock_or_data, init, exclude)
    inp = fit_inputs(mock_or_data, images=img, exclude=mask)
    problem, data = inp.problem, inp.data
    n_pix = int(np.sum(np.asarray(problem.mask)))
    chi2, k, results = [], [], []
    for order in orders:
        res = fit_cab(mock_or_data, images=img[None], init=init, seed=seed, n_max=order,
                      exclude=exclude, **fit_cab_options)
        params = {name: jnp.asarray(v[0]) for name, v in res.params.items()}
        lens, light, ps = res.model.build(params)
        chi2.append(float(log_likelihood(problem, data, lens, light, ps).chi2))
        k.append(res.model.space.size + n_linear(light, ps))
        results.append(res)
        if log is not None:
            log(f"source order {order}: chi2 {chi2[-1]:.1f}, {k[-1]} parameters, "
                f"converged {bool(res.converged[0])}")
    chi2, k = np.asarray(chi2), np.asarray(k)
    bic = chi2 + k * np.log(n_pix)
    return SourceOrderBIC(orders, chi2, k, bic, n_pix, orders[int(np.argmin(bic))],
                          tuple(results), np.array([bool(r.converged[0]) for r in results]))
