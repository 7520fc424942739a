"""PSJ1606's session-11 CAB (commit 8a1e72c): how far the satellite light's centre of each
realisation is from the nearest likelihood sample, converged vs unconverged.

Usage: ``python examples/results/real_quads/satellite_light_lock.py > satellite_light_lock.txt``
(needs git and the shared real_quads folder).
"""

from pathlib import Path

import numpy as np
from optimum_compare import RESULTS, committed_result  # this folder's

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit._inputs import fit_inputs
from jaxcab.io.real_quads import find_real_quads, load_real_quad

COMMIT, LENS = "8a1e72c", "PSJ1606-2333"


def main() -> None:
    r = committed_result(COMMIT, RESULTS / LENS / "cab.npz")
    q = load_real_quad(find_real_quads(Path(__file__).parents[2] / "real_quads.py") / LENS)
    problem = fit_inputs(q.observation).problem
    xs, ys = np.asarray(problem.x).ravel(), np.asarray(problem.y).ravel()
    ok = np.asarray(r.converged)
    d = np.array([np.hypot(xs - a, ys - b).min() for a, b in np.asarray(r.params[
        "satellite_center"])])
    print(f"{LENS} CAB of {COMMIT}: {int(ok.sum())}/{ok.size} converged")
    print(f"  converged: satellite light's centre to the nearest sample (arcsec) "
          f"{np.round(d[ok], 5).tolist()}")
    print(f"  unconverged: median {np.median(d[~ok]):.2g}, max {d[~ok].max():.2g}; "
          f"{int(np.sum(d[~ok] < 1e-9))} of {int((~ok).sum())} within 1e-9 arcsec")


if __name__ == "__main__":
    main()
