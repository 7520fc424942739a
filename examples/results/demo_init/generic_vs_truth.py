"""The demo's three quick-size mocks: the EPL + shear fit from the data alone (init="generic", the
global search) against the fit started at the true lens (init="truth", the demo's default), with
the demo's own settings (n_starts, max_steps of SIZES["quick"]). Loss, convergence and the largest
flux-ratio difference between the two.

Usage: ``python examples/results/demo_init/generic_vs_truth.py > generic_vs_truth.txt``
(walls are of a loaded 2-core box, run niced beside two real-quad fits: not timings).
"""

import time

import numpy as np

from jaxcab.demo import CASES, SIZES, demo_mock
from jaxcab.fit import fit_macromodel

for size in ("quick",):
    s = SIZES[size]
    for case, conf, seed in CASES:
        m = demo_mock(case, conf, seed, size)
        out = {}
        for init in ("generic", "truth"):
            t = time.time()
            r = fit_macromodel(
                m,
                "epl_shear",
                seed=seed,
                init=init,
                n_starts=s["n_starts"],
                max_steps=s["max_steps"],
            )
            out[init] = r
            print(
                size,
                case,
                init,
                f"loss {r.loss:.2f} conv {r.converged} grad {r.grad_norm:.2g} "
                f"theta_E {float(r.params['theta_E']):.4f} wall {time.time() - t:.0f}s",
                flush=True,
            )
        d = np.max(np.abs(out["generic"].log_flux_ratios - out["truth"].log_flux_ratios))
        print(
            "   max |F_generic - F_truth|",
            round(float(d), 4),
            "true F",
            np.round(m.truth.log_flux_ratios, 3),
            flush=True,
        )
