"""Do the large CAB errors of a calibration row sit on flat directions of the loss? From the
per-mock tables of ``examples/sys_uncert.py`` (those with a ``hess_min`` column): per row, the
used fits split by max |S| > ``--big``, the median smallest whitened Hessian eigenvalue of each
group, the fraction of each group below ``--flat``, and sigma_s (the paper's estimator) and the
robust width 1.4826 median |S| over all used fits and over those not below ``--flat``.

    python examples/sys_uncert_flat.py \\
        examples/results/sys_uncert/core/mocks_c2.0-baseline-core.csv \\
        examples/results/sys_uncert/ss3/mocks_c2.0-baseline-ss3.csv \\
        examples/results/sys_uncert/core/mocks_c2.0-baseline-noiseless-pmin700-core.csv \\
        --out examples/results/sys_uncert/flat_directions.md
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from jaxcab.stats import systematic_covariance


def _rows(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """S (m, 6) and hess_min (m,) of the used fits of one per-mock table."""
    from _calibration_rows import read_mocks

    used = [m for m in read_mocks(path) if m["used"]]
    return np.array([m["S"] for m in used]), np.array([m["hess_min"] for m in used])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tables", nargs="+", type=Path)
    ap.add_argument("--big", type=float, default=0.5)
    ap.add_argument("--flat", type=float, default=1e-4)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    lines = [f"max |S| > {args.big:g} is 'large'; a whitened Hessian eigenvalue below "
             f"{args.flat:g} is 'flat'.", "",
             "| row | used | large | median hess_min large / small | flat among large / small "
             "| sigma_s all / not flat | robust all / not flat |",
             "|---|---|---|---|---|---|---|"]
    for path in args.tables:
        s, h = _rows(path)
        big = np.max(np.abs(s), axis=1) > args.big
        flat = h < args.flat

        def med(mask, h=h):
            return f"{np.median(h[mask]):.1e}" if mask.any() else "-"

        def frac(mask, flat=flat):
            return f"{np.mean(flat[mask]):.0%}" if mask.any() else "-"

        row = path.stem.removeprefix("mocks_")
        lines.append(
            f"| {row} | {len(h)} | {int(big.sum())} | {med(big)} / {med(~big)} | "
            f"{frac(big)} / {frac(~big)} | {systematic_covariance(s)[0]:.3f} / "
            f"{systematic_covariance(s[~flat])[0]:.3f} (n = {int((~flat).sum())}) | "
            f"{1.4826 * np.median(np.abs(s)):.3f} / {1.4826 * np.median(np.abs(s[~flat])):.3f} |")
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
