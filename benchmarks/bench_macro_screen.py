"""Does screening the macromodel's starts lose the global optimum? ``fit_macromodel`` from
the data with every start run to the end (the old default) vs with a screen
(``screen_steps``, ``keep``: every start runs ``screen_steps`` BFGS steps, only the ``keep``
best go on; :class:`jaxcab.fit.optimise.BFGSOptions`), on the same mocks, with the fit from
the true lens as a third reference (project issue 20).

For each mock (the baseline case, configurations x seeds, ``--size full``: the paper's 200 x
200 frame at 0.05", theta_E = 3", 40-pixel cutouts, supersampling 3, a real AEGIS host;
``--size quick``: theta_E = 1.5", 100 x 100, 20-pixel cutouts, supersampling 2):

- ``all``: ``fit_macromodel(Observation.from_mock(mock, keep_truth=False))`` with
  ``screen_steps=None`` (every start to ``max_steps``, then the polish likewise);
- ``screen``: the same with ``screen_steps``, ``keep`` (``--screen``, ``--keep``);
- ``truth``: ``fit_macromodel(mock, init="truth", screen_steps=None)`` (the true lens's
  basin; a reference).

Every result is scored by the same ``-log L`` (imaging + image positions, no prior; the
``neg_log_l`` of ``bench_macro_global.py``); the global optimum of a mock is the lowest score
of the three; a fit "reaches" it within ``--dloss`` (default 1). Walls are per fit, in one
process (the compiled programs are shared by mocks of one size: only the first mock pays the
compilations). Rows are appended to ``--out`` (JSON lines) as each mock finishes; ``--report
FILE`` prints the table of such a file.

    python benchmarks/bench_macro_screen.py [--size full|quick] [--seeds 1 2 3]
        [--configs cross cusp fold] [--screen 40] [--keep 3] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from bench_macro_global import SIGMA_ASTRO, flux_ratios, neg_log_l

SIZES = {"full": dict(n_pix=200, theta_E=3.0, cutout_size=40, supersampling=3),
         "quick": dict(n_pix=100, theta_E=1.5, cutout_size=20, supersampling=2)}
METHODS = ("all", "screen", "truth")


def run_one(config: str, seed: int, args) -> dict:
    from jaxcab.fit import fit_macromodel
    from jaxcab.fit._inputs import fit_inputs
    from jaxcab.likelihood.positions import ImagePositions
    from jaxcab.mocks import make_mock
    from jaxcab.observation import Observation

    mock = make_mock("baseline", config, args.p_min, seed=seed, pixel_scale=0.05,
                     **SIZES[args.size])
    obs = Observation.from_mock(mock, keep_truth=False)
    inp = fit_inputs(obs)
    positions = ImagePositions(SIGMA_ASTRO)
    res = {}
    for name, source, kw in (("all", obs, dict(init="generic", screen_steps=None)),
                             ("screen", obs, dict(init="generic", screen_steps=args.screen,
                                                  keep=args.keep)),
                             ("truth", mock, dict(init="truth", screen_steps=None))):
        t0 = time.perf_counter()
        r = fit_macromodel(source, "epl_shear", seed=seed, **kw)
        wall = time.perf_counter() - t0
        res[name] = dict(nll=neg_log_l(r.model, inp.problem, inp.data, positions, r.params),
                         F=flux_ratios(r.model, r.params), wall=wall,
                         converged=bool(r.converged),
                         steps=int(np.sum(r.start_steps)
                                   + np.sum((r.search or {}).get("polish_steps", 0))))
        print(f"  {config} seed {seed} {name}: -logL {res[name]['nll']:.2f}, "
              f"{res[name]['steps']} steps, {wall:.0f} s", flush=True)
    best = min(res, key=lambda k: res[k]["nll"])
    out = dict(config=config, seed=seed, size=args.size, screen=args.screen, keep=args.keep,
               best=best)
    for name, r in res.items():
        out[name] = dict(dloss=r["nll"] - res[best]["nll"], wall=r["wall"], steps=r["steps"],
                         max_dF=float(np.max(np.abs(r["F"] - res[best]["F"]))),
                         converged=r["converged"])
    return out


def report(rows, dloss: float) -> None:
    print(f"global optimum = lowest -log L of the three fits; reached = within {dloss}")
    print(f"{'mock':>14} " + " ".join(f"{m:>26}" for m in METHODS))
    for r in rows:
        cells = [f"{r[m]['dloss']:8.2f} dF{r[m]['max_dF']:5.2f} {r[m]['wall']:4.0f}s"
                 f" {r[m]['steps']:4d}" for m in METHODS]
        print(f"{r['config']:>7} s{r['seed']:<5} " + " ".join(f"{c:>26}" for c in cells))
    for m in METHODS:
        n_ok = sum(r[m]["dloss"] < dloss for r in rows)
        later = rows[1:] if len(rows) > 1 else rows  # the first mock pays the compilations
        print(f"{m:>7}: reached the global optimum in {n_ok}/{len(rows)}; median wall "
              f"{np.median([r[m]['wall'] for r in later]):.0f} s after the first mock, "
              f"median BFGS steps {np.median([r[m]['steps'] for r in rows]):.0f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", choices=tuple(SIZES), default="quick")
    ap.add_argument("--configs", nargs="+", default=["cross", "cusp", "fold"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--p-min", type=float, default=700.0)
    ap.add_argument("--screen", type=int, default=40)
    ap.add_argument("--keep", type=int, default=3)
    ap.add_argument("--dloss", type=float, default=1.0)
    ap.add_argument("--out", default="bench_macro_screen.jsonl")
    ap.add_argument("--report", metavar="FILE", help="print the table of an earlier run")
    args = ap.parse_args(argv)
    if args.report:
        with open(args.report) as f:
            report([json.loads(line) for line in f if line.strip()], args.dloss)
        return
    rows = []
    for seed in args.seeds:
        for config in args.configs:
            print(f"mock {config} seed {seed}", flush=True)
            rows.append(run_one(config, seed, args))
            with open(args.out, "a") as f:
                f.write(json.dumps(rows[-1]) + "\n")
    report(rows, args.dloss)


if __name__ == "__main__":
    main()
