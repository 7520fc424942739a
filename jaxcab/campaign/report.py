"""Campaign reports: what the paper shows, from a results store.

:func:`write_report` writes, into ``DIR/report`` (or ``out``):

- ``results.csv``: one row per (task, method, flux ratio): truth, prediction, sigma,
  Delta F = F_pred - F_true and delta F = Delta F / sqrt(sigma² + sigma_meas²) (paper Eq.
  prediction_errors, F_true the smooth-lens value, so the subhalo case is compared with the
  flux ratios without the subhalo, as in the paper);
- ``prediction_errors.png``: the Delta F and delta F histograms per case and method with the
  10% (|Delta F| = ln 1.1) and 3 sigma / 5 sigma lines (Fig. summary_FR_prediction);
- ``false_positives.csv``: per case and method, the mocks (and flux ratios) beyond 10%,
  3 sigma, 5 sigma;
- ``true_positives.csv``: mocks whose observed flux ratios differ from the smooth-lens ones (a
  subhalo): per case and method, how many have a perturbed pair (|F_obs - F_true| > 10%), on
  how many the anomaly is detected (the prediction > 3 sigma, > 5 sigma from the observed
  ratio on a perturbed pair; sigma² = sigma_model² + sigma_meas²), on how many it could be
  (the anomaly itself > 3 sigma) and on how many the model absorbs it (the prediction nearer
  the observed ratio than the smooth one on the most perturbed pair) (paper §4.3);
- ``systematics.csv``: per group with CAB fits, sigma_s and PCC = c² / sigma_s² of
  S = F_true - F_hat (:func:`jaxcab.stats.systematic_covariance`) with bootstrap errors over
  the mocks, in the layout of Table sys_uncert, next to the paper's value where the row
  matches one;
- ``slope_vs_error.png``: S_ij against |t - 1| per group, with +-3 sigma_s (Fig.
  slope_vs_pred_error);
- ``report.md``: all the tables and the figures.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from jaxcab._atomic import atomic_path, save_figure, write_text_atomic
from jaxcab.campaign.calibrate import calibration_from_results
from jaxcab.campaign.spec import METHODS
from jaxcab.campaign.store import Store
from jaxcab.stats import PAIR_LABELS, SIGMA_MEAS

TEN_PERCENT = float(np.log(1.1))
LEVELS = (3.0, 5.0)
METHOD_NAMES = {"epl_shear": "EPL+shear", "epl_shear_multipoles": "EPL+shear+multipoles",
                "cab": "CAB"}

def _f(v) -> float:
    return float("nan") if v is None else float(v)


def prediction_table(results: list[dict], sigma_meas: float = SIGMA_MEAS) -> list[dict]:
    """One row per (result, method, flux ratio); see the module docstring."""
    rows = []
    for r in results:
        s = r["settings"]
        for method in METHODS:
            fit = r["fits"].get(method)
            if fit is None:
                continue
            pred = np.array([_f(v) for v in fit["F_pred"]])
            sig = (np.full(6, np.nan) if fit["sigma"] is None
                   else np.array([_f(v) for v in fit["sigma"]]))
            true = np.asarray(r["F_true"], float)
            obs = np.asarray(r["F_obs"], float)
            d = pred - true
            nd = d / np.sqrt(sig**2 + sigma_meas**2)
            for k, lab in enumerate(PAIR_LABELS):
                rows.append({
                    "id": r["id"], "group": r["group"], "case": r["case"],
                    "configuration": r["configuration"], "p_min": r["p_min"],
                    "snr_arc": r["snr_arc"], "t": r["t"], "a4": r["a4"],
                    "cutout_arcsec": s["cutout_size"] * s["pixel_scale"],
                    "method": method, "pair": lab, "F_true": true[k], "F_obs": obs[k],
                    "F_pred": pred[k], "sigma": sig[k], "delta_F": d[k], "norm_delta_F": nd[k],
                    "converged": bool(fit["converged"]), "sigma_kind": fit["sigma_kind"],
                })
    return rows


def _by(rows, *keys):
    out: dict = {}
    for row in rows:
        out.setdefault(tuple(row[k] for k in keys), []).append(row)
    return out


def false_positive_table(rows: list[dict]) -> list[dict]:
    """Per (case, method): mocks and flux ratios with |Delta F| > 10%, |delta F| > 3, > 5;
    ``n_nan``: flux ratios without a prediction or sigma (not counted as anomalies)."""
    out = []
    for (case, method), rs in sorted(_by(rows, "case", "method").items(),
                                     key=lambda kv: (kv[0][0], METHODS.index(kv[0][1]))):
        ids = sorted({r["id"] for r in rs})
        rec = {"case": case, "method": METHOD_NAMES[method], "n_mocks": len(ids),
               "n_flux_ratios": len(rs)}
        for name, key, thr in (("10pct", "delta_F", TEN_PERCENT), ("3sigma", "norm_delta_F", 3.0),
                               ("5sigma", "norm_delta_F", 5.0)):
            bad = [r for r in rs if np.isfinite(r[key]) and abs(r[key]) > thr]
            rec[f"mocks_{name}"] = len({r["id"] for r in bad})
            rec[f"ratios_{name}"] = len(bad)
        rec["n_nan"] = sum(1 for r in rs if not np.isfinite(r["norm_delta_F"]))
        rec["n_unconverged_mocks"] = len({r["id"] for r in rs if not r["converged"]})
        out.append(rec)
    return out


def true_positive_table(rows: list[dict], sigma_meas: float = SIGMA_MEAS) -> list[dict]:
    """Per (case, method), over the mocks with a pair perturbed by more than 10%
    (|F_obs - F_true| > ln 1.1; cases without such mocks are left out): ``mocks_detected_3sigma``
    / ``_5sigma`` (some perturbed pair with |F_pred - F_obs| / sqrt(sigma² + sigma_meas²) above
    3 / 5), ``mocks_detectable_3sigma`` (some perturbed pair with |F_obs - F_true| above 3 of
    the same sigma: a detection is possible), ``mocks_absorbed`` (on the most perturbed pair
    |F_pred - F_obs| < |F_pred - F_true|), ``n_nan`` (perturbed pairs without a sigma)."""
    out = []
    for (case, method), rs in sorted(_by(rows, "case", "method").items(),
                                     key=lambda kv: (kv[0][0], METHODS.index(kv[0][1]))):
        pert = _by([r for r in rs if abs(r["F_obs"] - r["F_true"]) > TEN_PERCENT], "id")
        if not pert:
            continue
        rec = {"case": case, "method": METHOD_NAMES[method], "n_mocks": len({r["id"] for r in rs}),
               "mocks_perturbed_10pct": len(pert)}
        det3 = det5 = can = absorbed = n_nan = 0
        for prs in pert.values():
            tot = np.array([np.sqrt(r["sigma"] ** 2 + sigma_meas**2) for r in prs])
            off = np.array([abs(r["F_pred"] - r["F_obs"]) for r in prs]) / tot
            size = np.array([abs(r["F_obs"] - r["F_true"]) for r in prs]) / tot
            n_nan += int(np.sum(~np.isfinite(tot)))
            det3 += bool(np.any(off > 3.0))
            det5 += bool(np.any(off > 5.0))
            can += bool(np.any(size > 3.0))
            top = max(prs, key=lambda r: abs(r["F_obs"] - r["F_true"]))
            absorbed += bool(abs(top["F_pred"] - top["F_obs"]) < abs(top["F_pred"] - top["F_true"]))
        rec.update(mocks_detected_3sigma=det3, mocks_detected_5sigma=det5,
                   mocks_detectable_3sigma=can, mocks_absorbed=absorbed, n_nan=n_nan)
        out.append(rec)
    return out


def systematics_table(results: list[dict], n_boot: int = 1000, seed: int = 0) -> list[dict]:
    """Per group with CAB fits: the :class:`~jaxcab.campaign.calibrate.Calibration` summary
    (sigma_s, PCC with bootstrap std over mocks, the fits left out, the paper's row of Table
    sys_uncert where it matches)."""
    out = []
    for (group,), rs in _by(results, "group").items():
        rs = [r for r in rs if "cab" in r["fits"]]
        if not rs:
            continue
        cal = calibration_from_results(rs)
        if cal.n_used == 0:
            continue
        row = cal.summary(n_boot, seed)
        st = cal.settings
        out.append({"group": group,
                    "cutout_arcsec": round(st["cutout_size"] * st["pixel_scale"], 2),
                    "psf_sigma_mas": round(st["psf_sigma"] * 1e3),
                    "pixel_mas": round(st["pixel_scale"] * 1e3), "case": st["case"],
                    "deflector": st["deflector"], "n_mocks": row["n_used"],
                    "n_failed_or_unconverged": len(rs) - row["n_used"],
                    "sigma_s": row["sigma_s"], "sigma_s_err": row["sigma_s_err"],
                    "pcc": row["pcc"], "pcc_err": row["pcc_err"],
                    "paper_sigma_s": row["paper_sigma_s"], "paper_pcc": row["paper_pcc"],
                    "median_snr_arc": row["median_snr_arc"]})
    return out


def _write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        write_text_atomic(path, "")
        return
    with atomic_path(path) as tmp, open(tmp, "x", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _md_table(rows: list[dict], fmt: dict | None = None) -> str:
    if not rows:
        return "(none)\n"
    fmt = fmt or {}
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        cells = []
        for k in keys:
            v = r[k]
            if isinstance(v, float):
                cells.append("—" if not np.isfinite(v) else format(v, fmt.get(k, ".3g")))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_prediction_errors(rows: list[dict], path: Path) -> None:
    """Delta F (top) and delta F (bottom) histograms, one column per case, one colour per
    method; lines at +-10%, +-3 sigma (dashed), +-5 sigma (dotted)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = sorted({r["case"] for r in rows})
    fig, axes = plt.subplots(2, len(cases), figsize=(4.2 * len(cases), 6.5), squeeze=False)
    colours = {"epl_shear": "C0", "epl_shear_multipoles": "C2", "cab": "C3"}
    for j, case in enumerate(cases):
        rs = [r for r in rows if r["case"] == case]
        for i, (key, lim) in enumerate((("delta_F", 0.3), ("norm_delta_F", 10.0))):
            ax = axes[i, j]
            bins = np.linspace(-lim, lim, 31)
            for method in METHODS:
                v = np.array([r[key] for r in rs if r["method"] == method])
                v = v[np.isfinite(v)]
                if v.size:
                    ax.hist(np.clip(v, -lim, lim), bins, histtype="step", lw=1.6,
                            color=colours[method], label=f"{METHOD_NAMES[method]} ({v.size})")
            if i == 0:
                for x in (-TEN_PERCENT, TEN_PERCENT):
                    ax.axvline(x, color="g", lw=1)
                ax.set_xlabel(r"$\Delta\mathcal{F}_{ij}$ (outliers piled at the edges)")
                ax.set_title(case)
            else:
                for k, ls in zip(LEVELS, ("--", ":"), strict=True):
                    for x in (-k, k):
                        ax.axvline(x, color="g", ls=ls, lw=1)
                ax.set_xlabel(r"$\delta\mathcal{F}_{ij}$")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def plot_slope_vs_error(results: list[dict], systematics: list[dict], path: Path) -> None:
    """S_ij = F_true - F_hat (CAB) against |t - 1|, one panel per group, +-3 sigma_s."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sig = {s["group"]: s["sigma_s"] for s in systematics}
    groups = [g for g in dict.fromkeys(r["group"] for r in results) if g in sig]
    fig, axes = plt.subplots(1, len(groups), figsize=(4.5 * len(groups), 3.6), squeeze=False)
    for ax, g in zip(axes[0], groups, strict=True):
        for r in results:
            f = r["fits"].get("cab")
            if r["group"] != g or f is None or not f["converged"]:
                continue
            s = np.asarray(r["F_true"], float) - np.array([_f(v) for v in f["F_pred"]])
            ax.plot(np.full(6, abs(r["t"] - 1.0)), s, ".", color="C0", ms=4)
        for y in (-3 * sig[g], 3 * sig[g]):
            ax.axhline(y, color="g", ls="--", lw=1)
        ax.set_xlabel("|t - 1|")
        ax.set_ylabel(r"$S_{ij}$")
        ax.set_title(f"{g} (sigma_s = {sig[g]:.3f})", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def write_report(campaign_dir: str | Path, out: str | Path | None = None) -> Path:
    """Write the report of a campaign folder (see the module docstring); returns the path of
    ``report.md``. ``ValueError`` if the store holds no result yet."""
    store = Store(campaign_dir)
    results = store.results()
    if not results:
        raise ValueError(f"{campaign_dir}: no finished task to report on")
    out = Path(campaign_dir) / "report" if out is None else Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = prediction_table(results)
    fp = false_positive_table(rows)
    tp = true_positive_table(rows)
    sys_rows = systematics_table(results)
    _write_csv(out / "results.csv", rows)
    _write_csv(out / "false_positives.csv", fp)
    _write_csv(out / "true_positives.csv", tp)
    _write_csv(out / "systematics.csv", sys_rows)
    plot_prediction_errors(rows, out / "prediction_errors.png")
    if sys_rows:
        plot_slope_vs_error(results, sys_rows, out / "slope_vs_error.png")
    st = store.status()
    kinds = sorted({(METHOD_NAMES[r["method"]], r["sigma_kind"]) for r in rows})
    timing = np.array([r["timings"]["total_s"] for r in results])
    spec_file = Path(campaign_dir) / "spec.toml"
    if spec_file.is_file():
        write_text_atomic(out / "spec.toml", spec_file.read_text())
    md = [f"# Campaign `{store.name}`\n",
          f"Made by `jaxcab campaign report {campaign_dir}` from the spec in `spec.toml` "
          "(copied here).\n",
          f"{st['done']}/{st['total']} tasks done, {st['failed']} failed, {st['pending']} "
          f"pending. Task time: median {np.median(timing):.0f} s, total "
          f"{timing.sum() / 3600:.2f} CPU-process hours.\n",
          "Delta F = F_pred - F_true (smooth lens), delta F = Delta F / sqrt(sigma² + "
          f"{SIGMA_MEAS}²). Uncertainties: "
          + "; ".join(f"{m}: {k}" for m, k in kinds) + ".\n",
          "## Prediction errors\n", "![prediction errors](prediction_errors.png)\n",
          "## False positives (mocks with at least one flux ratio beyond; flux ratios)\n",
          _md_table(fp)]
    if tp:
        md += ["## True positives (mocks with a pair perturbed > 10% by a subhalo; detected: "
               "prediction > 3 / 5 sigma from the observed ratio on a perturbed pair; "
               "detectable: the anomaly itself > 3 sigma; absorbed: the prediction nearer the "
               "observed ratio than the smooth one on the most perturbed pair)\n", _md_table(tp)]
    if sys_rows:
        md += ["## CAB systematics (Table sys_uncert layout; errors: bootstrap over mocks)\n",
               _md_table(sys_rows), "## S_ij against |t - 1|\n",
               "![slope vs error](slope_vs_error.png)\n"]
    if store.failed_ids():
        md.append("## Failed tasks\n")
        md += [f"- `{tid}`: {store.failure(tid)['error'][:200]}\n"
               for tid in sorted(store.failed_ids())]
    write_text_atomic(out / "report.md", "\n".join(md))
    return out / "report.md"
