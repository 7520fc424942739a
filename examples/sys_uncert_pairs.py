"""A variant of the CAB fit against the rows it varies, on the same high-SNR mocks: paired per
mock (same seeds), from the per-mock tables of ``examples/sys_uncert.py``. Variants:
``tan3`` (free 2nd and 3rd tangential derivatives of lambda_tan against SIE + MST, issue 18)
``core`` (the source Sérsic with a quarter-pixel soft core against none, issue 17) and ``ss3``
(mocks and fits at supersampling 3 against 1).

    python examples/sys_uncert_pairs.py tan3 [--out examples/results/sys_uncert]
        [--pairs c2.0-baseline-noiseless-pmin700,...]
    python examples/sys_uncert_pairs.py core --variant-dir examples/results/sys_uncert/core \\
        --pairs c2.0-baseline,c2.0-baseline-noiseless-pmin700
    python examples/sys_uncert_pairs.py ss3 --variant-dir examples/results/sys_uncert/ss3 \
        --pairs c2.0-baseline

Writes ``<variant>_vs_<base>.md`` and ``.csv`` into the variant's folder: per row, the mocks
used by both, sigma_s by the paper's estimator (rms of S over the six pairs of every mock, then
over mocks, as ``jaxcab.stats.systematic_covariance``), the robust width 1.4826 median |S|, and
the median of the per-mock ratio max|S|_variant / max|S|_base.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from jaxcab.stats import systematic_covariance

#: variant -> (label of the rows it varies, its description in the table head)
VARIANTS = {"tan3": ("sie", "SIE+MST"), "core": ("no_core", "no core"),
            "ss3": ("ss1", "supersampling 1")}


def _read(path: Path) -> dict[str, tuple[np.ndarray, bool]]:
    """seed-keyed S (6,) and used flag of one per-mock table (the id's hash differs by CAB)."""
    from _calibration_rows import read_mocks

    return {m["seed"]: (m["S"], m["used"]) for m in read_mocks(path)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("variant", choices=sorted(VARIANTS))
    ap.add_argument("--out", type=Path, default=Path("examples/results/sys_uncert"),
                    help="the folder of the rows' per-mock tables")
    ap.add_argument("--variant-dir", type=Path, default=None,
                    help="the folder of the variant's tables (default: --out)")
    ap.add_argument("--pairs", default="c2.0-baseline-noiseless-pmin700,"
                                       "c2.5-multipoles-noiseless-pmin700")
    args = ap.parse_args()
    var = args.variant
    base_label, base_head = VARIANTS[var]
    var_dir = args.out if args.variant_dir is None else args.variant_dir
    rows = []
    for base in args.pairs.split(","):
        base_path = args.out / f"mocks_{base}.csv"
        var_path = var_dir / f"mocks_{base}-{var}.csv"
        if not (base_path.exists() and var_path.exists()):
            print(f"skipped {base}: {base_path} or {var_path} missing")
            continue
        b, v = _read(base_path), _read(var_path)
        both = sorted((k for k in b if k in v and b[k][1] and v[k][1]), key=int)
        s_b = np.array([b[k][0] for k in both])
        s_v = np.array([v[k][0] for k in both])
        ratio = np.max(np.abs(s_v), axis=1) / np.max(np.abs(s_b), axis=1)
        row = {"row": base, "n_both": len(both)}
        for name, s in ((base_label, s_b), (var, s_v)):
            row[f"sigma_s_{name}"] = float(systematic_covariance(s)[0])
            row[f"robust_{name}"] = float(1.4826 * np.median(np.abs(s)))
        row["median_maxS_ratio"] = float(np.median(ratio))
        row[f"frac_{var}_better"] = float(np.mean(ratio < 1.0))
        rows.append(row)
    if not rows:
        raise SystemExit("no pair of tables found")
    stem = var_dir / f"{var}_vs_{base_label}"
    with open(stem.with_suffix(".csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [f"| row | mocks used by both | sigma_s {base_head} | sigma_s {var} | robust "
             f"{base_head} | robust {var} | median max|S| {var} / {base_head} | {var} smaller "
             "max|S| |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['row']} | {r['n_both']} | {r[f'sigma_s_{base_label}']:.3f} | "
                     f"{r[f'sigma_s_{var}']:.3f} | {r[f'robust_{base_label}']:.3f} | "
                     f"{r[f'robust_{var}']:.3f} | {r['median_maxS_ratio']:.2f} | "
                     f"{r[f'frac_{var}_better']:.0%} |")
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
