"""NUTS posteriors (:class:`~jaxcab.fit.sample.Posterior`) as arviz ``InferenceData``.

:func:`to_inference_data` puts one or several posteriors (independent chains of one set-up)
in the ``posterior`` group, one variable per named constrained parameter (extra axes named
``<name>_dim_k``), plus ``log_flux_ratios`` (coordinate ``pair`` = ``F01 .. F23``, natural
logs, :data:`jaxcab.stats.PAIR_LABELS` order) and ``magnifications`` (coordinate ``image``,
|mu|); the ``sample_stats`` group holds ``lp`` (the log density), ``diverging``,
``n_steps`` (integration steps) and ``step_size``.

R-hat needs two chains or more. One posterior is one chain; with ``split=True`` (the default
for a single posterior) its two halves become two chains, as
:func:`jaxcab.fit.sample.split_diagnostics` does, so that arviz's (rank-normalised, split)
R-hat and ESS are defined. :func:`flux_ratio_summary` is ``arviz.summary`` of the flux
ratios (mean, sd, HDI, MCSE, ``ess_bulk``, ``ess_tail``, ``r_hat``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from jaxcab.fit.sample import Posterior
from jaxcab.stats import PAIR_LABELS


def _import_arviz():
    """arviz (0.23) writes a daily stamp file on its first import of the day (a temporary file
    then a rename): two processes importing it at once, such as pytest-xdist workers on a
    fresh machine or just after midnight, race and one fails with FileNotFoundError. The
    other's rename has then succeeded, so a second import finds today's stamp and passes."""
    try:
        import arviz
    except FileNotFoundError:
        import arviz
    return arviz


az = _import_arviz()


def _chains(posteriors, split: bool | None) -> tuple[list[Posterior], bool]:
    if isinstance(posteriors, Posterior):
        posteriors = [posteriors]
    posteriors = list(posteriors)
    if not posteriors or not all(isinstance(p, Posterior) for p in posteriors):
        raise ValueError("to_inference_data needs a Posterior or a sequence of Posteriors")
    n = {p.n_samples for p in posteriors}
    if len(n) != 1:
        raise ValueError(f"chains must have one length, got {sorted(n)}")
    names = {tuple(sorted(p.samples)) for p in posteriors}
    if len(names) != 1:
        raise ValueError("chains must come from one set-up (the same parameter names)")
    split = len(posteriors) == 1 if split is None else bool(split)
    if split and n.pop() < 8:
        raise ValueError("splitting a chain needs at least 8 draws")
    return posteriors, split


def _stack(arrays: list[np.ndarray], split: bool) -> np.ndarray:
    """(chain, draw, ...) from per-chain (n, ...) arrays; halves as chains if ``split``."""
    if split:
        halves = []
        for a in arrays:
            h = a.shape[0] // 2
            halves += [a[:h], a[h:2 * h]]
        arrays = halves
    return np.stack([np.asarray(a) for a in arrays])


def to_inference_data(
    posteriors: Posterior | Sequence[Posterior], *, split: bool | None = None
) -> az.InferenceData:
    """An arviz ``InferenceData`` of one or several posteriors (see the module docstring).
    ``split``: cut each chain in two halves (default: only for a single posterior)."""
    chains, split = _chains(posteriors, split)
    post = {name: _stack([p.samples[name] for p in chains], split)
            for name in sorted(chains[0].samples)}
    post["log_flux_ratios"] = _stack([p.log_flux_ratios for p in chains], split)
    post["magnifications"] = _stack([p.magnifications for p in chains], split)
    dims = {"log_flux_ratios": ["pair"], "magnifications": ["image"]}
    coords = {"pair": list(PAIR_LABELS), "image": list(range(4))}
    stats = {
        "lp": _stack([p.logdensity for p in chains], split),
        "diverging": _stack([np.asarray(p.divergent, dtype=bool) for p in chains], split),
        "n_steps": _stack([p.num_integration_steps for p in chains], split),
        "step_size": _stack([np.full(p.n_samples, p.step_size) for p in chains], split),
    }
    attrs = {"inference_library": "blackjax (jaxcab.fit.sample)", "split_chains": int(split),
             "acceptance_rate": [float(p.acceptance_rate) for p in chains]}
    return az.from_dict(posterior=post, sample_stats=stats, coords=coords, dims=dims,
                        attrs=attrs)


def flux_ratio_summary(posteriors: Posterior | Sequence[Posterior], *,
                       split: bool | None = None, hdi_prob: float = 0.68):
    """``arviz.summary`` (a pandas DataFrame, one row per ``log_flux_ratios[Fij]``) with
    R-hat and bulk/tail ESS."""
    idata = to_inference_data(posteriors, split=split)
    return az.summary(idata, var_names=["log_flux_ratios"], hdi_prob=hdi_prob)
