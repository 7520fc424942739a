"""S of the rerun (this folder) against the committed c2.0-baseline row (``../flat/``), by
task id: run from the project root after

    python examples/sys_uncert.py --rows c2.0-baseline --scale 0.12 \
        --store /tmp/su_store --out examples/results/sys_uncert/gstop_check
"""

import csv
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
PAIRS = ("F01", "F02", "F03", "F12", "F13", "F23")


def read(path):
    with open(path) as f:
        return {r["id"]: r for r in csv.DictReader(f)}


new = read(HERE / "mocks_c2.0-baseline.csv")
old = read(HERE.parent / "flat" / "mocks_c2.0-baseline.csv")
diffs = []
for k in new:
    a = np.array([float(new[k][f"S_{p}"]) for p in PAIRS])
    b = np.array([float(old[k][f"S_{p}"]) for p in PAIRS])
    diffs.append(np.max(np.abs(a - b)))
    print(f"{k[-16:]}  max|dS| {diffs[-1]:.1e}  max|S| {np.max(np.abs(b)):.3f}  "
          f"hess_min {float(old[k]['hess_min']):.1e} -> {float(new[k]['hess_min']):.1e}  "
          f"certified {old[k]['certified']} -> {new[k]['certified']}")
print(f"{len(diffs)} mocks: median max|dS| {np.median(diffs):.1e}, largest {np.max(diffs):.1e}")
