"""Table sys_uncert (paper Appendix C-D) with jaxcab's own calibration: every row is a
:func:`jaxcab.campaign.calibrate.calibrate_systematics` run (high-SNR Sérsic-host mocks, one
CAB fit each from the true CAB quantities, certified), side by side with the paper.

    python examples/sys_uncert.py [--rows all|NAME,...] [--scale 1.0] [--workers 1]
        [--store campaigns/sys_uncert] [--out examples/results/sys_uncert]

Resumable: each row is a campaign folder under ``--store``; rerunning only fits the mocks
that are missing. ``--scale`` multiplies every row's number of mocks (e.g. 0.2 for a quick
look). Writes ``table.csv``, ``table.md`` and one S-against-|mu| figure per row, from the
mocks finished so far (a row's ``n_used`` says how many).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

#: (name, calibrate_systematics keywords, number of mocks): the paper's rows, then rows that
#: separate the SNR dependence (noiseless images at the SNR of the paper's 27-mock suite)
#: The rows committed were run before the least-squares polish existed (polish="none"); the
#: polish is measured separately on the row's uncertified fits (examples/sys_uncert_polish.py).
NO_POLISH = dict(polish="none")
NOISELESS = dict(polish="none", p_min=700.0, images="noiseless")
ROWS = [
    ("c2.0-baseline", dict(**NO_POLISH, case="baseline"), 100),
    # the bias alone at the SNR of the paper's 27-mock suite: noiseless images, P_min = 700
    ("c2.0-baseline-noiseless-pmin700", dict(**NOISELESS, case="baseline"), 100),
    ("c2.5-multipoles-noiseless-pmin700", dict(**NOISELESS, case="multipoles_physical",
                                               cutout_size=50), 30),
    ("c2.5-multipoles-sis-noiseless-pmin700", dict(**NOISELESS, case="multipoles_physical",
                                                   cutout_size=50, cab="sis"), 30),
    ("c2.0-multipoles-noiseless-pmin700", dict(**NOISELESS, case="multipoles_physical"), 30),
    ("c2.0-subhalo-noiseless-pmin700", dict(**NOISELESS, case="subhalo"), 30),
    ("c1.5-baseline-noiseless-pmin700", dict(**NOISELESS, case="baseline", cutout_size=30),
     30),
    # hosts 0.75 x smaller (paltas' D_A(z_cat) / D_A(1.9) for z_cat ~ 0.5)
    ("c2.0-baseline-noiseless-pmin700-size0.75", dict(**NOISELESS, case="baseline",
                                                      source_size_scale=0.75), 30),
    # the paper's rows at its P_min = 5e5 (SNR_arc ~ 2.5e4 here)
    ("c2.5-multipoles", dict(**NO_POLISH, case="multipoles_physical", cutout_size=50), 30),
    ("c2.5-multipoles-sis", dict(**NO_POLISH, case="multipoles_physical", cutout_size=50,
                                 cab="sis"), 30),
    ("c2.0-multipoles", dict(**NO_POLISH, case="multipoles_physical"), 30),
    ("c2.0-subhalo", dict(**NO_POLISH, case="subhalo"), 30),
    ("c2.5-multipoles-psf120", dict(**NO_POLISH, case="multipoles_physical", cutout_size=50,
                                    psf_sigma=0.12), 30),
    ("c2.5-multipoles-pix25", dict(**NO_POLISH, case="multipoles_physical", cutout_size=100,
                                   pixel_scale=0.025), 10),
    # beyond the paper (issue 18): the CAB with free 2nd and 3rd tangential derivatives of
    # lambda_tan (CurvedArcTan3) on the mocks of the SIE + MST rows (same seeds: paired)
    ("c2.0-baseline-noiseless-pmin700-tan3", dict(**NOISELESS, case="baseline", cab="tan3"),
     100),
    ("c2.5-multipoles-noiseless-pmin700-tan3", dict(**NOISELESS, case="multipoles_physical",
                                                    cutout_size=50, cab="tan3"), 30),
    # the source Sérsic with a soft core of a quarter pixel (fit_cab(sersic_core="auto")), so
    # that its centre cannot lock onto a traced ray; same mocks as the rows without (paired).
    # Written with --out examples/results/sys_uncert/core
    ("c2.0-baseline-core", dict(**NO_POLISH, case="baseline", sersic_core="auto"), 30),
    ("c2.0-baseline-noiseless-pmin700-core", dict(**NOISELESS, case="baseline",
                                                  sersic_core="auto"), 100),
    # mocks and fits at supersampling 3 (the 27-mock suite's): a ray every third of a pixel
    ("c2.0-baseline-ss3", dict(**NO_POLISH, case="baseline", supersampling=3), 30),
    # the 25 mas row without noise (2.5" = 100 px cutouts: 4x the pixels of the 50 mas row)
    ("c2.5-multipoles-pix25-noiseless-pmin700", dict(**NOISELESS, case="multipoles_physical",
                                                     cutout_size=100, pixel_scale=0.025), 30),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default="all")
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--store", default="campaigns/sys_uncert")
    ap.add_argument("--out", default="examples/results/sys_uncert")
    ap.add_argument("--table-only", action="store_true",
                    help="only write the table from the finished mocks (no fitting)")
    args = ap.parse_args()
    from jaxcab.campaign.calibrate import calibrate_systematics, load_calibration

    names = [r[0] for r in ROWS] if args.rows == "all" else args.rows.split(",")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = []
    for name, kw, n in ROWS:
        if name not in names:
            continue
        n = max(1, round(n * args.scale))
        store = Path(args.store) / name
        if args.table_only and not store.exists():
            continue
        print(f"== {name}: {n} mocks", flush=True)
        if args.table_only:
            try:
                cal = load_calibration(store, n_mocks=n, **kw)
            except ValueError as err:  # no finished mock yet
                print(f"   skipped: {err}")
                continue
        else:
            cal = calibrate_systematics(n_mocks=n, out=store, n_workers=args.workers, **kw)
        row = {"row": name, **cal.summary()}
        row["not_used"] = ";".join(row["not_used"])
        table.append(row)
        cal.plot_vs_magnification(out / f"S_vs_mu_{name}.png")
        _write_mocks(out / f"mocks_{name}.csv", cal)
        _write(out, table)


def _write_mocks(path: Path, cal) -> None:
    """One line per mock: S_ij, the true |mu| and lambda_tan, the fitted |mu|, the smallest
    whitened Hessian eigenvalue, certified, used."""
    from jaxcab.stats import PAIR_LABELS

    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", *[f"S_{p}" for p in PAIR_LABELS], *[f"mu_{i}" for i in range(4)],
                    *[f"lambda_tan_{i}" for i in range(4)], *[f"mu_fit_{i}" for i in range(4)],
                    "hess_min", "snr_arc", "certified", "used"])
        for k, tid in enumerate(cal.ids):
            w.writerow([tid, *cal.errors[k], *cal.mu_true[k], *cal.lambda_tan_true[k],
                        *cal.mu_fit[k], cal.hess_min[k], cal.snr_arc[k],
                        bool(cal.certified[k]), bool(cal.used[k])])


def _write(out: Path, table: list[dict]) -> None:
    keys = ["row", "case", "cutout_size", "pixel_scale", "psf_sigma", "deflector", "p_min",
            "images", "n_mocks", "n_used", "n_certified", "median_snr_arc", "sigma_s",
            "sigma_s_err", "sigma_mad", "pcc", "pcc_12", "paper_sigma_s", "paper_pcc",
            "not_used"]
    with open(out / "table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(table)
    (out / "table.json").write_text(json.dumps(table, indent=1, default=float))
    lines = ["| row | case | cutout \" | PSF mas | pixel mas | CAB | P_min | images | mocks | "
             "used (certified) | median SNR_arc | sigma_s (paper's estimator) | robust sigma "
             "(1.4826 median abs S) | PCC (12-pair) | paper sigma_s | paper PCC |",
             "|" + "---|" * 16]
    for r in table:
        lines.append(
            f"| {r['row']} | {r['case']} | {r['cutout_size'] * r['pixel_scale']:g} | "
            f"{r['psf_sigma'] * 1e3:g} | {r['pixel_scale'] * 1e3:g} | {r['deflector']} | "
            f"{r['p_min']:g} | {r['images']} | {r['n_mocks']} | {r['n_used']} "
            f"({r['n_certified']}) | {r['median_snr_arc']:.3g} | {r['sigma_s']:.3f} "
            f"+- {r['sigma_s_err']:.3f} | {r['sigma_mad']:.3f} | {r['pcc']:.2f} "
            f"({r['pcc_12']:.2f}) | {r['paper_sigma_s']:.3f} | {r['paper_pcc']:.2f} |")
    (out / "table.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
