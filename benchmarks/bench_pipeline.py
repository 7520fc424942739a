"""The whole chain of one quad, timed step by step: from the image to the CAB flux-ratio
prediction with its uncertainty budget, compile included (project issue 20).

    nice -n 19 python benchmarks/bench_pipeline.py [--quick] [--supersampling S]
        [--n-realizations N] [--n-pix N] [--cutout-size N] [--theta-e TH] [--seed S]
        [--configuration cross|cusp|fold] [--p-min P] [--json PATH] [--no-log-compiles]
        [--no-screen] [--cab-warm-start]

What a user does, with the public API only:

1. ``make_mock("baseline", configuration, p_min, seed)`` at the paper's sizes (200 x 200
   frame at 0.05", theta_E = 3", 40 x 40 cutouts, supersampling 3, real AEGIS host), turned
   into ``Observation.from_mock(mock, keep_truth=False)``: the fits see the image, the
   instrument, the cutouts and the image positions, never the truth;
2. ``fit_macromodel(obs, "epl_shear", init="generic")``: the global search from the image
   positions, the multi-start BFGS and its polish;
3. ``fit_cab(obs, init=macro, n_realizations=N, sample="laplace")``: N residual-resampled
   realisations fitted in one compiled BFGS call, then the Laplace (Fisher) Sigma_stat and
   Sigma_sys: the budget ``sigma``.

Timed and printed as a table: ``import jaxcab`` (``python -X importtime``: the sum of every
module's own time, and the wall of a bare ``python -c "import jaxcab"``), ``python -m
jaxcab --help`` (wall), the in-process import of the fitting layer, each fit's wall with its
parts (the global search; the optimiser's ``compile_s`` / ``run_s``; residual resampling;
the Laplace budget -- these three are timed by wrapping the library functions
``jaxcab.fit.macro.search_starts``, ``jaxcab.fit.cab.residual_realizations`` and
``jaxcab.fit.cab.cab_laplace`` in a timer from this script; no library code is changed),
and the total. With the compile log on (default; ``--no-log-compiles`` to skip), JAX's own
log records of each phase are counted: the programs traced, lowered and compiled by XLA and
the seconds spent in each, the top XLA compilations listed by time. The machine load
(``os.getloadavg``) is printed before and after each step, and each step's CPU seconds
(``time.process_time``, all threads) beside its wall: this 2-core box is shared.
The persistent compilation cache stays off (a cold start is what is measured).

Printed last: whether each fit converged, and the flux ratios predicted by both fits vs the
mock's truth -- the truth is read only for this final comparison (labelled so).

``--quick``: a smaller problem (theta_E = 1.5", 100 x 100 frame at 0.05", 20 x 20 cutouts,
supersampling 2, 10 realisations; any explicit option overrides): the run times shrink, the
compile times do not (XLA's cost depends on the programs, not on the array sizes).
``--json PATH``: the breakdown as JSON; ``--report PATH`` prints the tables of such a file.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import platform
import re
import subprocess
import sys
import time

import numpy as np

FULL = dict(n_pix=200, theta_E=3.0, cutout_size=40, supersampling=3, n_realizations=30)
QUICK = dict(n_pix=100, theta_E=1.5, cutout_size=20, supersampling=2, n_realizations=10)
PIXEL_SCALE = 0.05
PAIRS = ("F01", "F02", "F03", "F12", "F13", "F23")


def load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


# ---------------------------------------------------------------------- the compile log
_PATTERNS = {
    "trace": re.compile(r"Finished tracing (?:\+ transforming )?(.+?) for p?jit in "
                        r"([0-9.eE+-]+) sec"),
    "lower": re.compile(r"Finished jaxpr to MLIR module conversion (.+?) in "
                        r"([0-9.eE+-]+) sec"),
    "compile": re.compile(r"Finished XLA compilation of (.+?) in ([0-9.eE+-]+) sec"),
    "cache_hit": re.compile(r"Persistent compilation cache hit for '(.+?)'"),
}


def is_eager_op(name: str) -> bool:
    """Whether a compiled program is one jnp / lax operation called outside jit (each such
    call compiles one small program per operation, shape and dtype: ``jit(multiply)``)."""
    import jax

    op = name.removeprefix("jit(").removesuffix(")").lstrip("_")
    return hasattr(jax.numpy, op) or hasattr(jax.lax, op)


class CompileLog(logging.Handler):
    """Collects JAX's tracing / lowering / XLA-compilation log records (emitted at DEBUG
    level when ``jax_log_compiles`` is off: nothing is printed)."""

    LOGGERS = ("jax._src.dispatch", "jax._src.interpreters.pxla", "jax._src.compiler",
               "jax._src.pjit")

    def __init__(self):
        super().__init__(logging.DEBUG)
        self.events: list[tuple[str, str, float]] = []  # (kind, name, seconds)

    def emit(self, record):
        msg = record.getMessage()
        for kind, pat in _PATTERNS.items():
            m = pat.search(msg)
            if m:
                sec = float(m.group(2)) if kind != "cache_hit" else 0.0
                self.events.append((kind, m.group(1), sec))
                return

    def install(self):
        for name in self.LOGGERS:
            lg = logging.getLogger(name)
            lg.setLevel(logging.DEBUG)
            lg.propagate = False
            lg.addHandler(self)

    @staticmethod
    def summary(events) -> dict:
        out = {}
        for kind in _PATTERNS:
            ev = [e for e in events if e[0] == kind]
            out[f"n_{kind}"] = len(ev)
            if kind != "cache_hit":
                out[f"{kind}_s"] = round(sum(e[2] for e in ev), 3)
        comp = [e for e in events if e[0] == "compile"]
        out["top_compiles"] = [[name, round(sec, 3)]
                               for _, name, sec in sorted(comp, key=lambda e: -e[2])[:8]]
        eager = [e for e in comp if is_eager_op(e[1])]
        out["n_compile_eager_ops"] = len(eager)
        out["compile_eager_ops_s"] = round(sum(e[2] for e in eager), 3)
        by_name: dict[str, list[float]] = {}
        for _, name, sec in comp:
            by_name.setdefault(name, []).append(sec)
        out["by_name"] = sorted(([n, len(v), round(sum(v), 3)] for n, v in by_name.items()),
                                key=lambda r: -r[2])[:12]
        traced: dict[str, list[float]] = {}
        for kind, name, sec in events:
            if kind == "trace":
                traced.setdefault(name, []).append(sec)
        out["trace_by_name"] = sorted(([n, len(v), round(sum(v), 3)]
                                       for n, v in traced.items()), key=lambda r: -r[2])[:12]
        return out


class Phases:
    """Wall time, load and compile-log counts of each named step."""

    def __init__(self, log: CompileLog | None):
        self.log = log
        self.rows: dict[str, dict] = {}

    @contextlib.contextmanager
    def __call__(self, name: str):
        n0 = len(self.log.events) if self.log else 0
        load0 = load()
        print(f"[{time.strftime('%H:%M:%S')}] {name} ... (load {load0[0]:.2f})", flush=True)
        t0, c0 = time.perf_counter(), time.process_time()
        row = dict(load_before=load0)
        self.rows[name] = row
        try:
            yield row
        finally:
            row["wall_s"] = round(time.perf_counter() - t0, 3)
            row["cpu_s"] = round(time.process_time() - c0, 3)  # all threads of this process
            row["load_after"] = load()
            if self.log:
                row["jax"] = CompileLog.summary(self.log.events[n0:])
            print(f"[{time.strftime('%H:%M:%S')}] {name}: {row['wall_s']:.1f} s", flush=True)


class Timer:
    """Wraps a module attribute (a library function) in a timer: seconds of each call."""

    def __init__(self, module, name: str):
        self.module, self.name = module, name
        self.calls: list[float] = []
        self.original = getattr(module, name)

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return self.original(*args, **kwargs)
            finally:
                self.calls.append(time.perf_counter() - t0)

        setattr(module, name, timed)

    @property
    def total(self) -> float:
        return float(sum(self.calls))


# ---------------------------------------------------------------------- import times
def import_times(python: str) -> dict:
    """``python -X importtime -c "import jaxcab"`` (sum of every module's own time, the
    cumulative time of jaxcab itself, the process wall) and ``python -m jaxcab --help``
    (wall), in fresh processes."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (os.getcwd(), os.environ.get("PYTHONPATH", "")) if p)}
    t0 = time.perf_counter()
    r = subprocess.run([python, "-X", "importtime", "-c", "import jaxcab"], env=env,
                       capture_output=True, text=True, check=True)
    wall_import = time.perf_counter() - t0
    total_us, jaxcab_us, n_mod = 0, None, 0
    for line in r.stderr.splitlines():
        m = re.match(r"import time:\s+(\d+)\s+\|\s+(\d+)\s+\|(\s*)(\S+)", line)
        if not m:
            continue
        total_us += int(m.group(1))
        n_mod += 1
        if m.group(4) == "jaxcab" and len(m.group(3)) <= 1:
            jaxcab_us = int(m.group(2))
    t0 = time.perf_counter()
    h = subprocess.run([python, "-m", "jaxcab", "--help"], env=env, capture_output=True,
                       text=True)
    wall_help = time.perf_counter() - t0
    return dict(importtime_total_s=total_us / 1e6, importtime_jaxcab_cumulative_s=(
        None if jaxcab_us is None else jaxcab_us / 1e6), modules_imported=n_mod,
        import_wall_s=wall_import, help_wall_s=wall_help, help_rc=h.returncode)


# ---------------------------------------------------------------------- main
def parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the smaller problem (docstring)")
    ap.add_argument("--supersampling", type=int)
    ap.add_argument("--n-realizations", type=int)
    ap.add_argument("--n-pix", type=int)
    ap.add_argument("--cutout-size", type=int)
    ap.add_argument("--theta-e", type=float)
    ap.add_argument("--configuration", default="cross", choices=("cross", "cusp", "fold"))
    ap.add_argument("--p-min", type=float, default=700.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", help="write the breakdown here")
    ap.add_argument("--report", metavar="JSON", help="print the tables of an earlier run's JSON")
    ap.add_argument("--no-screen", action="store_true",
                    help="the macromodel's starts all run to the end (screen_steps=None)")
    ap.add_argument("--resample", default="cab", choices=("cab", "macro"),
                    help="fit_cab's resample: whose residuals the realisations resample "
                         "(the session-14 runs: macro)")
    ap.add_argument("--cab-warm-start", action="store_true",
                    help="fit_cab(warm_start=True): the realisations start from the first's fit")
    ap.add_argument("--no-log-compiles", action="store_true",
                    help="do not collect JAX's compile log records")
    args = ap.parse_args(argv)
    size = dict(QUICK if args.quick else FULL)
    for key, val in (("n_pix", args.n_pix), ("theta_E", args.theta_e),
                     ("cutout_size", args.cutout_size), ("supersampling", args.supersampling),
                     ("n_realizations", args.n_realizations)):
        if val is not None:
            size[key] = val
    return args, size


def fmt_row(name, wall, detail="") -> str:
    w = "" if wall is None else f"{wall:8.1f}"
    return f"  {name:<44} {w:>8}  {detail}"


def main(argv=None):
    args, size = parse(argv)
    if args.report:
        with open(args.report) as f:
            report(json.load(f))
        return
    os.environ.setdefault("JAXCAB_NO_COMPILE_CACHE", "1")
    log = None if args.no_log_compiles else CompileLog()
    if log:
        log.install()
    phases = Phases(log)
    t_start = time.perf_counter()
    reduced = {k: (v, FULL[k]) for k, v in size.items() if v != FULL[k]}
    print(f"bench_pipeline: {'quick' if args.quick else 'full'} size {size}"
          + (f"; reduced from the full size (value, full): {reduced}" if reduced else ""),
          flush=True)
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} CPUs, "
          f"nice {os.nice(0)}, load {load()}", flush=True)

    with phases("import jaxcab (subprocesses)") as row:
        imp = import_times(sys.executable)
        row.update(imp)

    with phases("import jaxcab + fit layer (in process)") as row:
        import jax

        import jaxcab
        import jaxcab.fit.cab as cab_module
        import jaxcab.fit.macro as macro_module
        from jaxcab.fit import fit_cab, fit_macromodel
        from jaxcab.mocks import make_mock
        from jaxcab.observation import Observation
        jax.numpy.zeros(1).block_until_ready()  # the backend's start-up
        row["devices"] = [str(d) for d in jax.devices()]
    if not jax.config.jax_enable_x64:
        raise SystemExit("float64 is off: jaxcab should have switched it on")
    t_search = Timer(macro_module, "search_starts")
    t_resample = Timer(cab_module, "residual_realizations")
    t_laplace = Timer(cab_module, "cab_laplace")

    with phases("make_mock (not in the user's chain)") as row:
        mock = make_mock("baseline", args.configuration, args.p_min, seed=args.seed,
                         n_pix=size["n_pix"], theta_E=size["theta_E"],
                         pixel_scale=PIXEL_SCALE, cutout_size=size["cutout_size"],
                         supersampling=size["supersampling"])
        obs = Observation.from_mock(mock, keep_truth=False)
        row["snr_arc"] = float(mock.snr_arc)
        row["cutouts"] = [[int(c.ny), int(c.nx)] for c in mock.cutouts]

    with phases("fit_macromodel epl_shear (generic)") as row:
        macro = fit_macromodel(obs, "epl_shear", seed=args.seed, init="generic",
                               **(dict(screen_steps=None) if args.no_screen else {}))
        search = macro.search or {}
        row.update(search_s=t_search.total, compile_s=macro.compile_s, run_s=macro.run_s,
                   converged=bool(macro.converged), loss=float(macro.loss),
                   grad_norm=macro.grad_norm, best_stage=search.get("best_stage"),
                   start_steps=np.asarray(macro.start_steps).tolist(),
                   polish_steps=np.asarray(search.get("polish_steps", [])).tolist(),
                   start_converged=np.asarray(macro.start_converged).tolist())

    m_row = phases.rows["fit_macromodel epl_shear (generic)"]
    m_row["other_s"] = m_row["wall_s"] - m_row["search_s"] - m_row["compile_s"] - m_row["run_s"]

    with phases("fit_cab (N realisations, sample='laplace')") as row:
        cab = fit_cab(obs, n_realizations=size["n_realizations"], init=macro, seed=args.seed,
                      resample=args.resample,
                      sample="laplace", warm_start=args.cab_warm_start)
        row.update(resample_s=t_resample.total, compile_s=cab.compile_s, run_s=cab.run_s,
                   laplace_s=t_laplace.total, n_converged=int(cab.n_converged),
                   n_realizations=int(cab.converged.size), stat_kind=cab.stat_kind,
                   steps_best=np.asarray(cab.steps)[np.arange(cab.steps.shape[0]),
                                                    np.asarray(cab.best)].tolist())
    c_row = phases.rows["fit_cab (N realisations, sample='laplace')"]
    c_row["other_s"] = (c_row["wall_s"] - c_row["resample_s"] - c_row["compile_s"]
                        - c_row["run_s"] - c_row["laplace_s"])
    total_process = time.perf_counter() - t_start
    chain = (phases.rows["import jaxcab + fit layer (in process)"]["wall_s"]
             + m_row["wall_s"] + c_row["wall_s"])

    jax_all = CompileLog.summary(log.events) if log else None
    truth = np.asarray(mock.truth.log_flux_ratios)  # the truth: read here, for this only
    cab_sigma = cab.sigma if cab.sigma is not None else np.full(6, np.nan)
    out = dict(
        command=" ".join([os.path.basename(sys.executable), *sys.argv]),
        size=size, quick=bool(args.quick), reduced=reduced, seed=args.seed,
        configuration=args.configuration, p_min=args.p_min, pixel_scale=PIXEL_SCALE,
        machine=dict(node=platform.node(), cpus=os.cpu_count(), nice=os.nice(0),
                     python=platform.python_version(), jax=jax.__version__,
                     jaxcab=jaxcab.__version__, devices=phases.rows[
                         "import jaxcab + fit layer (in process)"]["devices"],
                     date=time.strftime("%Y-%m-%d %H:%M:%S %Z")),
        imports=imp, phases=phases.rows, chain_s=chain, process_s=total_process,
        jax_compile_log=jax_all,
        results=dict(
            macro_converged=bool(macro.converged), macro_loss=float(macro.loss),
            macro_grad_norm=macro.grad_norm, macro_best_stage=m_row["best_stage"],
            cab_converged=int(cab.n_converged), cab_n=int(cab.converged.size),
            stat_kind=cab.stat_kind,
            truth_log_flux_ratios_for_comparison_only=truth.tolist(),
            macro_log_flux_ratios=np.asarray(macro.log_flux_ratios).tolist(),
            cab_log_flux_ratios=np.asarray(cab.log_flux_ratios).tolist(),
            cab_sigma=np.asarray(cab_sigma).tolist()),
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1, default=float)
        print(f"wrote {args.json}", flush=True)
    report(out)


def report(out: dict) -> None:
    """Print the breakdown table, the compile log and the results of a run's JSON dict."""
    imp, rows = out["imports"], out["phases"]
    print("\n== breakdown (wall seconds; load = 1-min average before -> after) ==")
    print(f"  size {out['size']}; seed {out['seed']} {out['configuration']}; "
          f"devices {out['machine'].get('devices')}")
    print(fmt_row("step", None, "detail"))
    jc = imp["importtime_jaxcab_cumulative_s"]
    print(fmt_row("python -X importtime -c 'import jaxcab'", imp["importtime_total_s"],
                  f"= {imp['importtime_total_s']:.3f} s, the sum of {imp['modules_imported']} "
                  f"modules' own times; jaxcab cumulative "
                  f"{'?' if jc is None else f'{jc:.3f}'} s; process wall "
                  f"{imp['import_wall_s']:.3f} s"))
    print(fmt_row("python -m jaxcab --help", imp["help_wall_s"],
                  f"= {imp['help_wall_s']:.3f} s, process wall (rc {imp['help_rc']})"))
    for name, row in rows.items():
        if name.startswith("import jaxcab (sub"):
            continue
        detail = (f"cpu {row['cpu_s']:.0f} s; load {row['load_before'][0]:.2f} -> "
                  f"{row['load_after'][0]:.2f}")
        if "jax" in row:
            j = row["jax"]
            detail += (f"; jax: {j['n_compile']} XLA compiles {j['compile_s']:.1f} s "
                       f"({j['n_compile_eager_ops']} eager ops {j['compile_eager_ops_s']:.1f} s)"
                       f", {j['n_trace']} traces {j['trace_s']:.1f} s, {j['n_lower']} "
                       f"lowerings {j['lower_s']:.1f} s")
        print(fmt_row(name, row["wall_s"], detail))
        if name.startswith("fit_macromodel"):
            print(fmt_row("  global search (search_starts)", row["search_s"]))
            print(fmt_row("  BFGS compile (starts + polish, incl. FD Hessian)",
                          row["compile_s"]))
            print(fmt_row("  BFGS run (starts + polish)", row["run_s"]))
            print(fmt_row("  rest (inputs, lens light, result)", row["other_s"]))
        if name.startswith("fit_cab"):
            print(fmt_row("  residual resampling", row["resample_s"]))
            print(fmt_row("  BFGS compile (incl. FD Hessian)", row["compile_s"]))
            print(fmt_row("  BFGS run (all realisations)", row["run_s"]))
            print(fmt_row("  Laplace budget (cab_laplace: Fisher + Sigma_sys)",
                          row["laplace_s"], f"stat_kind {row['stat_kind']}"))
            print(fmt_row("  rest (inputs, flux ratios, median)", row["other_s"]))
    cpu = sum(row.get("cpu_s", np.nan) for name, row in rows.items()
              if name.startswith(("import jaxcab + fit", "fit_macromodel", "fit_cab")))
    print(fmt_row("chain: import + macromodel + CAB + budget", out["chain_s"],
                  f"cpu {cpu:.0f} s; the issue's target: <= 120 s wall"))
    print(fmt_row("whole process (incl. subprocesses, mock)", out["process_s"]))

    jax_all = out["jax_compile_log"]
    if jax_all:
        print("\n== XLA compile seconds by program, per step (program xcount total_s) ==")
        for name, row in rows.items():
            if row.get("jax", {}).get("n_compile"):
                top = ", ".join(f"{n} x{k} {sec:.1f}" for n, k, sec in row["jax"]["by_name"][:5])
                print(f"  {name}: {top}")
        print(f"\n== JAX over the whole run: {jax_all['n_compile']} XLA compilations "
              f"({jax_all['compile_s']:.1f} s), {jax_all['n_trace']} traces "
              f"({jax_all['trace_s']:.1f} s), {jax_all['n_lower']} lowerings "
              f"({jax_all['lower_s']:.1f} s), {jax_all['n_cache_hit']} persistent-cache hits")
        print(f"  of which {jax_all['n_compile_eager_ops']} are eager jnp/lax operations "
              f"outside jit ({jax_all['compile_eager_ops_s']:.1f} s)")
        print("  top XLA compilations:")
        for name, sec in jax_all["top_compiles"]:
            print(f"    {sec:8.2f} s  {name}")

    r = out["results"]
    print("\n== results ==")
    print(f"macromodel: converged {r['macro_converged']} (best stage {r['macro_best_stage']}, "
          f"loss {r['macro_loss']:.2f}, grad norm {r['macro_grad_norm']})")
    print(f"CAB: converged {r['cab_converged']}/{r['cab_n']}, budget {r['stat_kind']}")
    print("log flux ratios; 'truth' is the mock's, read only for this comparison:")
    print(f"  {'':>4} {'truth':>8} {'epl_shear':>9} {'CAB':>8} {'sigma':>7} "
          f"{'(CAB-truth)/sigma':>18}")
    truth = r["truth_log_flux_ratios_for_comparison_only"]
    for k, name in enumerate(PAIRS):
        cab, sig = r["cab_log_flux_ratios"][k], r["cab_sigma"][k]
        print(f"  {name:>4} {truth[k]:8.4f} {r['macro_log_flux_ratios'][k]:9.4f} "
              f"{cab:8.4f} {sig:7.4f} {(cab - truth[k]) / sig:18.2f}")



if __name__ == "__main__":
    main()
