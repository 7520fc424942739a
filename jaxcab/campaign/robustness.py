"""The CAB robustness check over whole campaigns: one base store, one store per variant of the
analysis (the same mocks refitted, e.g. ``multipoles_farside_24px``), combined mock by mock.

:func:`combine` gives each base record a CAB covariance that includes the variants' shifts
(:func:`jaxcab.fit.checks.robustness.robust_covariance`); :func:`write_robustness_report` writes,
into ``out``:

- ``shifts.csv``: per mock and variant, the largest shift of the prediction from the base in
  combined sigma (``|F_v - F_0| / sqrt(sigma_v² + sigma_0²)``) and in F, and the largest
  |delta F| vs the truth of the base, the variant, and the base with the robust covariance;
- ``false_positives.csv`` / ``true_positives.csv``: the tables of
  :mod:`jaxcab.campaign.report` for the base and for the robust covariance, side by side;
- ``report.md``: the tables, and the mocks where a variant moved the prediction by more than
  :data:`SHIFT_FLAG` combined sigma.

Mocks are matched by their task id without the fit hash (group and mock spec), so the stores
must come from specs with the same groups and mocks; a mock missing from a variant store is
reported as such and keeps the base covariance plus the shifts of the variants that have it.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from jaxcab._atomic import write_text_atomic
from jaxcab.campaign.report import (
    SIGMA_MEAS,
    _md_table,
    _write_csv,
    false_positive_table,
    prediction_table,
    true_positive_table,
)
from jaxcab.campaign.store import Store
from jaxcab.fit.checks.robustness import robust_covariance

#: a variant shift beyond this many combined sigma flags the mock in the report
SHIFT_FLAG = 3.0


def mock_key(record: dict) -> str:
    """The task id without its fit hash: ``group-mockname``."""
    return record["id"].rsplit("-", 1)[0]


def _cab(record: dict) -> dict | None:
    fit = record["fits"].get("cab")
    if fit is None or fit["cov"] is None or not fit["converged"]:
        return None
    return fit


def combine(base: list[dict], variants: dict[str, list[dict]]) -> tuple[list[dict], list[dict]]:
    """``(robust records, shift rows)``: copies of the ``base`` records whose CAB fit has the
    robust covariance (``sigma_kind`` gets ``+variants``), and one row per (mock, variant)
    (see the module docstring). Base records without a usable CAB fit are left out of both."""
    by_variant = {name: {mock_key(r): r for r in recs} for name, recs in variants.items()}

    def max_delta(f, var, true):  # the largest |delta F| over the six ratios
        return float(np.max(np.abs(f - true) / np.sqrt(var + SIGMA_MEAS**2)))

    robust, rows = [], []
    for r in base:
        fit0 = _cab(r)
        if fit0 is None:
            continue
        key, true = mock_key(r), np.asarray(r["F_true"], float)
        f0, cov0 = np.asarray(fit0["F_pred"], float), np.asarray(fit0["cov"], float)
        fits = {name: _cab(recs[key]) if key in recs else None
                for name, recs in by_variant.items()}
        fv = {name: np.asarray(f["F_pred"], float) for name, f in fits.items() if f is not None}
        cov = robust_covariance(f0, cov0, np.stack(list(fv.values()))) if fv else cov0
        for name, fit_v in fits.items():
            row = {"mock": key, "configuration": r["configuration"], "variant": name,
                   "max_shift_sigma": np.nan, "max_shift_F": np.nan,
                   "base_max_abs_delta": max_delta(f0, np.diag(cov0), true),
                   "variant_max_abs_delta": np.nan,
                   "robust_max_abs_delta": max_delta(f0, np.diag(cov), true)}
            if fit_v is not None:
                var_v = np.diag(np.asarray(fit_v["cov"], float))
                d = np.abs(fv[name] - f0)
                row.update(max_shift_sigma=float(np.max(d / np.sqrt(np.diag(cov0) + var_v))),
                           max_shift_F=float(np.max(d)),
                           variant_max_abs_delta=max_delta(fv[name], var_v, true))
            rows.append(row)
        out = copy.deepcopy(r)
        out["fits"]["cab"].update(cov=cov.tolist(), sigma=np.sqrt(np.diag(cov)).tolist(),
                                  sigma_kind=f"{fit0['sigma_kind']}+variants")
        robust.append(out)
    return robust, rows


def _labelled(table: list[dict], label: str) -> list[dict]:
    return [{"covariance": label, **row} for row in table]


def write_robustness_report(base_dir: str | Path, variant_dirs: list[str | Path],
                            out: str | Path) -> Path:
    """Combine the CAB fits of the store ``base_dir`` with those of ``variant_dirs`` and write
    the report (see the module docstring) into ``out``; returns the path of ``report.md``.
    ``ValueError`` if the base store has no finished CAB fit."""
    base = [r for r in Store(base_dir).results() if r["fits"].get("cab") is not None]
    if not base:
        raise ValueError(f"{base_dir}: no finished CAB fit to check")
    variants = {Path(d).name: Store(d).results() for d in variant_dirs}
    robust, rows = combine(base, variants)
    base_rows = prediction_table([r for r in base if _cab(r) is not None])
    robust_rows = prediction_table(robust)
    fp = (_labelled(false_positive_table(base_rows), "base")
          + _labelled(false_positive_table(robust_rows), "base + variant shifts"))
    tp = (_labelled(true_positive_table(base_rows), "base")
          + _labelled(true_positive_table(robust_rows), "base + variant shifts"))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _write_csv(out / "shifts.csv", rows)
    _write_csv(out / "false_positives.csv", fp)
    _write_csv(out / "true_positives.csv", tp)
    n_done = {name: len(recs) for name, recs in variants.items()}
    moved = sorted({row["mock"] for row in rows if row["max_shift_sigma"] > SHIFT_FLAG})
    md = [f"# CAB robustness check of `{Path(base_dir).name}`\n",
          f"Made by `jaxcab campaign robustness {base_dir} "
          + " ".join(str(d) for d in variant_dirs) + "`.\n",
          f"Base: {len(base)} mocks with a CAB fit. Variants (finished tasks): "
          + ", ".join(f"`{k}` {v}" for k, v in n_done.items()) + ".\n",
          "Robust covariance: the base covariance plus d d^T for each variant's shift "
          "d = F_variant - F_base (`jaxcab.fit.robust_covariance`). |delta F| columns: the "
          f"largest over the six ratios, sigma² + {SIGMA_MEAS}² in the denominator.\n",
          f"Mocks where a variant moves the prediction by more than {SHIFT_FLAG:g} combined "
          f"sigma (the check's flag): {len(moved)}" + (": " + ", ".join(moved) if moved else "")
          + ".\n",
          "## Shifts\n", _md_table(rows, {"max_shift_sigma": ".2f", "max_shift_F": ".3f"}),
          "## False positives vs the smooth truth\n", _md_table(fp)]
    if tp:
        md += ["## True positives (see `jaxcab campaign report`)\n", _md_table(tp)]
    write_text_atomic(out / "report.md", "\n".join(md))
    return out / "report.md"
