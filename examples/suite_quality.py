"""Data quality of the paper's 27-mock suite at full resolution (issue: mocks, Appendix A).

Builds ``make_suite("paper27", seed=0)`` (0.05" pixels, 200 x 200, 2" cutouts, real AEGIS
hosts, SNR_arc drawn in the paper's 70-200 range) and writes a table of the achieved P_min
(target 400 / 700 / 900), SNR_arc, the number of draws each mock needed, the cutout sizes and
the finite-source magnifications, plus the same for the suite drawn without the SNR range.

    python examples/suite_quality.py --out examples/results/suite_quality

About 3 minutes on 2 CPU cores (compiles once per case, then ~1 s per mock).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import jaxcab  # noqa: F401  (float64)
from jaxcab.mocks.suites import suite_specs


def _rows(specs) -> list[dict]:
    rows = []
    for spec in specs:
        m = spec.build()
        t = m.truth
        rows.append({
            "name": spec.name, "configuration": t.configuration, "p_min_target": spec.p_min,
            "p_min": float(m.p_min), "snr_arc": float(m.snr_arc),
            "draws": int(m.settings["draws"]), "cutouts": [c.ny for c in m.cutouts],
            "abs_mu": np.round(np.asarray(t.magnification), 2).tolist(),
        })
        print(f"{spec.name}: P_min {m.p_min:.0f}, SNR_arc {m.snr_arc:.0f}, "
              f"draws {m.settings['draws']}", flush=True)
    return rows


def _summary(rows, label: str) -> list[str]:
    snr = np.array([r["snr_arc"] for r in rows])
    dev = np.array([abs(r["p_min"] / r["p_min_target"] - 1) for r in rows])
    return [
        f"- {label}: SNR_arc min {snr.min():.0f}, median {np.median(snr):.0f}, max "
        f"{snr.max():.0f}; {np.sum((snr > 70) & (snr < 200))}/{snr.size} in 70-200, "
        f"{np.sum((snr > 80) & (snr < 130))}/{snr.size} in 80-130; max |P_min/target - 1| "
        f"{dev.max():.3%}; draws per mock: {sum(r['draws'] for r in rows)} for {len(rows)}",
    ]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="suite_quality")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with_range = _rows(suite_specs("paper27", args.seed))
    without = _rows(suite_specs("paper27", args.seed, snr_arc_range=None))
    (out / "suite_quality.json").write_text(json.dumps(
        {"with_snr_range": with_range, "without_snr_range": without}, indent=1))
    lines = [f"# paper27 suite data quality (seed {args.seed}, full resolution)", "",
             "Made by `python examples/suite_quality.py --out examples/results/suite_quality`.",
             "", *_summary(with_range, "drawn with 70 < SNR_arc < 200 (the default)"),
             *_summary(without, "drawn without the SNR range"), "",
             "| mock | config | P_min | SNR_arc | draws | cutouts (px) | abs mu |",
             "|---|---|---|---|---|---|---|"]
    for r in with_range:
        lines.append(f"| {r['name']} | {r['configuration']} | {r['p_min']:.0f} | "
                     f"{r['snr_arc']:.0f} | {r['draws']} | {r['cutouts']} | {r['abs_mu']} |")
    lines += ["", "Without the range (same seeds; the first draw of each):", "",
              "| mock | SNR_arc | abs mu |", "|---|---|---|"]
    for r in without:
        lines.append(f"| {r['name']} | {r['snr_arc']:.0f} | {r['abs_mu']} |")
    (out / "suite_quality.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[:8]))


if __name__ == "__main__":
    main()
