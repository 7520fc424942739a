"""CurvedArcTan3 ("tan3": free 2nd and 3rd tangential derivatives of lambda_tan) against the
SIE + MST CAB on the same high-SNR mocks (issue 18): paired per mock (same seeds), from the
per-mock tables of ``examples/sys_uncert.py``.

    python examples/sys_uncert_tan3.py [--out examples/results/sys_uncert]
        [--pairs c2.0-baseline-noiseless-pmin700,...]

Writes ``tan3_vs_sie.md`` and ``tan3_vs_sie.csv``: per row, the mocks used by both, sigma_s by
the paper's estimator (rms of S over the six pairs of every mock, then over mocks, as
``jaxcab.stats.systematic_covariance``), the robust width 1.4826 median |S|, and the median of
the per-mock ratio max|S|_tan3 / max|S|_sie.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from jaxcab.stats import PAIR_LABELS, systematic_covariance


def _read(path: Path) -> dict[str, tuple[np.ndarray, bool]]:
    """seed-keyed S (6,) and used flag of one per-mock table (the id's hash differs by CAB)."""
    out = {}
    with open(path) as fh:
        for row in csv.DictReader(fh):
            seed = row["id"].split("-seed")[1].split("-")[0]
            s = np.array([float(row[f"S_{p}"]) for p in PAIR_LABELS])
            out[seed] = (s, row["used"] == "True")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("examples/results/sys_uncert"))
    ap.add_argument("--pairs", default="c2.0-baseline-noiseless-pmin700,"
                                       "c2.5-multipoles-noiseless-pmin700")
    args = ap.parse_args()
    rows = []
    for base in args.pairs.split(","):
        sie_path = args.out / f"mocks_{base}.csv"
        tan_path = args.out / f"mocks_{base}-tan3.csv"
        if not (sie_path.exists() and tan_path.exists()):
            print(f"skipped {base}: {sie_path.name} or {tan_path.name} missing")
            continue
        sie, tan = _read(sie_path), _read(tan_path)
        both = sorted(k for k in sie if k in tan and sie[k][1] and tan[k][1])
        s_sie = np.array([sie[k][0] for k in both])
        s_tan = np.array([tan[k][0] for k in both])
        ratio = np.max(np.abs(s_tan), axis=1) / np.max(np.abs(s_sie), axis=1)
        row = {"row": base, "n_both": len(both)}
        for name, s in (("sie", s_sie), ("tan3", s_tan)):
            row[f"sigma_s_{name}"] = float(systematic_covariance(s)[0])
            row[f"robust_{name}"] = float(1.4826 * np.median(np.abs(s)))
        row["median_maxS_ratio"] = float(np.median(ratio))
        row["frac_tan3_better"] = float(np.mean(ratio < 1.0))
        rows.append(row)
    if not rows:
        raise SystemExit("no pair of tables found")
    keys = list(rows[0])
    with open(args.out / "tan3_vs_sie.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    lines = ["| row | mocks used by both | sigma_s SIE+MST | sigma_s tan3 | robust SIE+MST | "
             "robust tan3 | median max|S| tan3 / SIE | tan3 smaller max|S| |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['row']} | {r['n_both']} | {r['sigma_s_sie']:.3f} | "
                     f"{r['sigma_s_tan3']:.3f} | {r['robust_sie']:.3f} | {r['robust_tan3']:.3f} "
                     f"| {r['median_maxS_ratio']:.2f} | {r['frac_tan3_better']:.0%} |")
    (args.out / "tan3_vs_sie.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
