"""The paper's experiment from the data only (issue 18): tables of a blind 27-mock campaign.

    jaxcab campaign run examples/campaigns/paper27_blind.toml --out campaigns/paper27_blind \
        --workers 2
    jaxcab campaign run examples/campaigns/paper27_multipoles_truth_start.toml \
        --out campaigns/paper27_multipoles_truth_start --workers 1
    python examples/paper_protocol.py campaigns/paper27_blind \
        --truth-start campaigns/paper27_multipoles_truth_start --out examples/results/paper_protocol

Writes into ``--out``: the campaign report of the blind store (``report.md``, ``results.csv``,
``false_positives.csv``, ``true_positives.csv``, ``prediction_errors.png``: the layout of the
paper's Fig. summary_FR_prediction), and ``protocol.md``: the false-positive counts beside the
paper's (§4), the subhalo detections, the EPL + shear + multipoles fits from the data against
the same model started from the true lens (``--truth-start``: a diagnostic store on the same
mocks; its loss says whether a miss is an unconverged fit or the likelihood's own optimum),
and the time per mock. Works on a store that is still running: it reports what has finished.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from jaxcab.campaign import Store
from jaxcab.campaign.report import (
    TEN_PERCENT,
    false_positive_table,
    prediction_table,
    true_positive_table,
    write_report,
)
from jaxcab.stats import SIGMA_MEAS

#: the paper's counts (§4.2-4.3, Fig. summary_FR_prediction), mocks of 9 beyond each threshold
PAPER_FALSE_POSITIVES = {
    ("multipoles", "EPL+shear"): (8, 9, 5),
    ("multipoles", "EPL+shear+multipoles"): (0, 0, 0),
    ("multipoles", "CAB"): (None, 0, 0),
    ("baseline", "EPL+shear"): (None, 0, 0),
    ("baseline", "CAB"): (None, 0, 0),
}
#: a fit from the data "missed" the optimum when the truth start ends this much lower (-log L)
LOSS_GAP = 1.0


def _paper(v) -> str:
    return "—" if v is None else str(v)


def counts_table(rows: list[dict]) -> list[str]:
    fp = {(r["case"], r["method"]): r for r in false_positive_table(rows)}
    out = ["| case | method | mocks | > 10% | paper | > 3σ | paper | > 5σ | paper | no σ "
           "(ratios) | unconverged mocks |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    order = ["EPL+shear", "EPL+shear+multipoles", "CAB"]
    for (case, method), r in sorted(fp.items(), key=lambda kv: (kv[0][0], order.index(kv[0][1]))):
        p = PAPER_FALSE_POSITIVES.get((case, method), (None, None, None))
        out.append(f"| {case} | {method} | {r['n_mocks']} | {r['mocks_10pct']} | {_paper(p[0])} "
                   f"| {r['mocks_3sigma']} | {_paper(p[1])} | {r['mocks_5sigma']} | "
                   f"{_paper(p[2])} | {r['n_nan']} | {r['n_unconverged_mocks']} |")
    return out


def detections_table(rows: list[dict]) -> list[str]:
    tp = true_positive_table(rows)
    out = ["| method | mocks | perturbed > 10% | detectable > 3σ | detected > 3σ | > 5σ | "
           "absorbed | no σ |", "|---|---|---|---|---|---|---|---|"]
    for r in tp:
        out.append(f"| {r['method']} | {r['n_mocks']} | {r['mocks_perturbed_10pct']} | "
                   f"{r['mocks_detectable_3sigma']} | {r['mocks_detected_3sigma']} | "
                   f"{r['mocks_detected_5sigma']} | {r['mocks_absorbed']} | {r['n_nan']} |")
    return out


def _max_norm(fit: dict, f_true) -> float:
    if fit["sigma"] is None:
        return float("nan")
    d = np.subtract(fit["F_pred"], f_true)
    return float(np.max(np.abs(d) / np.sqrt(np.square(fit["sigma"]) + SIGMA_MEAS**2)))


def truth_start_table(blind: list[dict], truth: list[dict]) -> list[str]:
    """Per multipole mock: the EPL + shear + multipoles fit from the data against the fit of
    the same model from the true lens (same data: the same mock spec)."""
    key = lambda r: (r["case"], r["configuration"], round(r["p_min_target"]), r["seed"])  # noqa: E731
    by = {key(r): r for r in truth}
    out = ["| mock | loss from data | from truth | data - truth | max abs ΔF data / truth | "
           "max abs δF data / truth | verdict |", "|---|---|---|---|---|---|---|"]
    for r in sorted(blind, key=lambda r: r["seed"]):
        fit = r["fits"].get("epl_shear_multipoles")
        t = by.get(key(r))
        if fit is None or t is None:
            continue
        tf = t["fits"]["epl_shear_multipoles"]
        gap = fit["loss"] - tf["loss"]
        dfa = np.max(np.abs(np.subtract(fit["F_pred"], r["F_true"])))
        dft = np.max(np.abs(np.subtract(tf["F_pred"], r["F_true"])))
        nda, ndt = _max_norm(fit, r["F_true"]), _max_norm(tf, r["F_true"])
        if gap > LOSS_GAP:
            verdict = "missed the optimum (search)"
        elif dfa <= TEN_PERCENT:
            verdict = "within 10%"
        elif np.isfinite(nda) and nda < 3:
            verdict = "> 10% but within 3σ (precision)"
        else:
            verdict = "at the optimum, biased"
        out.append(f"| {r['configuration']} P_min {r['p_min_target']:.0f} seed {r['seed']} | "
                   f"{fit['loss']:.1f} | {tf['loss']:.1f} | {gap:+.1f} | {dfa:.3f} / {dft:.3f} "
                   f"| {nda:.1f} / {ndt:.1f} | {verdict} |")
    return out


def cab_vs_start_table(results: list[dict]) -> list[str]:
    """Per mock: how far the CAB's ratios are from the truth and from the EPL + shear fit it
    started from (and whose residuals its realisations may resample)."""
    out = ["| mock | CAB data sets | rms (CAB - truth) | rms (EPL+shear - truth) | "
           "rms (CAB - EPL+shear) |", "|---|---|---|---|---|"]
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    for r in sorted(results, key=lambda r: (r["case"], r["seed"])):
        cab, epl = r["fits"].get("cab"), r["fits"].get("epl_shear")
        if cab is None or epl is None:
            continue
        fc, fe, ft = (np.asarray(v, float) for v in (cab["F_pred"], epl["F_pred"], r["F_true"]))
        how = cab.get("resample", "macro") if cab.get("images") == "residuals" else cab.get(
            "images", "noisy")
        out.append(f"| {r['case']} {r['configuration']} P_min {r['p_min_target']:.0f} seed "
                   f"{r['seed']} | {how} | {rms(fc - ft):.3f} | {rms(fe - ft):.3f} | "
                   f"{rms(fc - fe):.3f} |")
    return out


def timing_lines(results: list[dict]) -> list[str]:
    tot = np.array([r["timings"]["total_s"] for r in results])
    out = [f"Tasks finished: {len(results)}. Time per mock (whole task: mock, macromodels, CAB "
           f"and budget; two worker processes sharing the 2 cores): median {np.median(tot):.0f} s, "
           f"range {tot.min():.0f}-{tot.max():.0f} s, sum {tot.sum() / 3600:.2f} process-hours.",
           "", "| fit | median s | max s |", "|---|---|---|"]
    for m in ("epl_shear", "epl_shear_multipoles", "cab"):
        ts = [r["fits"][m]["time_s"] for r in results if m in r["fits"]]
        if ts:
            out.append(f"| {m} | {np.median(ts):.0f} | {np.max(ts):.0f} |")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("blind", help="the store of examples/campaigns/paper27_blind.toml")
    ap.add_argument("--truth-start", default=None,
                    help="the store of examples/campaigns/paper27_multipoles_truth_start.toml")
    ap.add_argument("--out", default="examples/results/paper_protocol")
    args = ap.parse_args()
    out = Path(args.out)
    write_report(args.blind, out)
    store = Store(args.blind)
    results = store.results()
    rows = prediction_table(results)
    st = store.status()
    md = ["# The paper's experiment from the data only (issue 18)\n",
          f"Store `{args.blind}`: {st['done']}/{st['total']} tasks done, {st['failed']} failed, "
          f"{st['pending']} pending. Command: see `examples/paper_protocol.py`.\n",
          "Every fit saw an Observation of its mock without the truth (`fit.blind = true`); "
          "the truth is read only in these tables.\n",
          "## False positives: mocks of each case beyond each threshold (paper §4)\n",
          *counts_table(rows), "",
          "## Subhalo mocks: the perturbed pairs\n", *detections_table(rows), ""]
    if args.truth_start:
        truth = Store(args.truth_start).results()
        md += ["## EPL + shear + multipoles on the multipole mocks: from the data vs from the "
               "true lens\n",
               f"Same mocks, same data; loss = -log L + the fit's weak start prior. A fit from "
               f"the data {LOSS_GAP:g} or more above the truth start's missed the optimum.\n",
               *truth_start_table(results, truth), ""]
    md += ["## The CAB against the macromodel it starts from\n",
           "With `cab_resample = \"macro\"` the CAB's 30 data sets are the EPL + shear fit's "
           "model plus its resampled residuals: if its ratios sit nearer the EPL + shear "
           "fit's than the truth, they inherit that fit's bias.\n",
           *cab_vs_start_table(results), "",
           "## Time\n", *timing_lines(results), ""]
    (out / "protocol.md").write_text("\n".join(md) + "\n")
    print((out / "protocol.md").read_text())


if __name__ == "__main__":
    main()
