"""An independent referee of jaxcab's CAB fits (issue 17, step 4): the same images fitted by
jaxcab (``fit_cab``, BFGS) and by lenstronomy's CAB (its ``ParticleSwarmOptimizer`` then an
L-BFGS-B polish on lenstronomy's own log-likelihood), both from the true CAB quantities, and
each code's log-likelihood evaluated at both optima.

    PYTHONPATH=$PWD python examples/sys_uncert_referee.py [--mocks hs0,cusp13,hs0_pmin5e4,...]
        [--out examples/results/sys_uncert] [--max-steps 1000] [--pso 40x60]
        [--polish-iter 150] [--from-jax-iter 60] [--seed 0]

Mocks (``--mocks``, comma separated, run in that order):

- ``hs<k>``: the high-SNR baseline mock k of ``suite_specs("high_snr", 0, k + 1,
  case="baseline", cutout_size=40, supersampling=1)`` (P_min 5e5), one noise realisation
  (``mock.noise_realizations(1, PRNGKey(seed))``);
- ``hs<k>_pmin5e4``: the same mock at P_min = 5e4 (``dataclasses.replace(spec, p_min=5e4)``),
  the lower-SNR control;
- ``cusp13``: the multipole cusp of seed 13 (``suite_specs("paper27")[13]``, the mock of
  ``examples/campaigns/multipoles_full.toml``: 0.05" pixels, 40-px cutouts, supersampling 3,
  AEGIS host), its noiseless model (``images=mock.model[None]``, results README §5).

Per mock:

1. jaxcab: ``fit_cab(mock, images=img, max_steps)`` from the truth -> F_jax, its loss and
   whitened gradient norm;
2. lenstronomy (``benchmarks/_lenstronomy_cab.LenstronomyCAB``, the same likelihood: PSF
   margin, exact-b_n Sérsic mapped onto lenstronomy's, point sources at supersampling 11),
   from the same start: its parameters scaled by the diagonal of its own finite-difference
   Hessian at the start (sigma_i = |d²(-log L)/dv_i²|^-1/2), a PSO of ``--pso`` particles x
   iterations in the box start +- 3 sigma_i (the start seeded as the global best), then
   scipy's L-BFGS-B (forward differences, step 1e-4 sigma_i, ``--polish-iter`` iterations)
   on -log L within jaxcab's parameter domain (n_sersic in [0.5, 8], R_sersic, beta > 0;
   unbounded, lenstronomy took the cusp's n_sersic to 0.17) -> F_len;
3. the same L-BFGS-B polish started at jaxcab's optimum (``--from-jax-iter``, 0 to skip):
   whether lenstronomy's likelihood can improve on jaxcab's point;
4. log L of both codes at the start, at both optima (jaxcab's log L is the likelihood
   alone, without the fit's prior and gauge terms).

Writes ``referee.csv`` (one row per mock, rewritten after each mock; a rerun skips mocks
already there), ``referee.md`` (the table) and ``referee_<mock>.npz`` (lenstronomy's vectors
``v`` at the start, after the PSO, at its optimum, at jaxcab's optimum and after the polish
from it; ``LenstronomyCAB.params_from_v`` maps them to jaxcab's parameters) under ``--out``.
Progress is printed per mock.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import fit_cab
from jaxcab.fit._init import cab_init
from jaxcab.fit._inputs import fit_inputs
from jaxcab.likelihood import log_likelihood
from jaxcab.mocks.suites import suite_specs

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from _lenstronomy_cab import LenstronomyCAB  # noqa: E402

PAIRS = ("01", "02", "03", "12", "13", "23")


# ------------------------------------------------------------------------------- mocks
def build(label: str, seed: int):
    """``(mock, images (1, ny, nx), description)`` of a mock label (module docstring)."""
    if label.startswith("hs"):
        body, _, variant = label[2:].partition("_")
        k = int(body)
        spec = suite_specs("high_snr", 0, k + 1, case="baseline", cutout_size=40,
                           supersampling=1)[k]
        if variant:
            if not variant.startswith("pmin"):
                raise ValueError(f"unknown variant {variant!r} in {label!r}")
            spec = dataclasses.replace(spec, p_min=float(variant[4:]))
        mock = spec.build()
        images = np.asarray(mock.noise_realizations(1, jax.random.PRNGKey(seed)))
        return mock, images, f"{spec.name}, one realisation"
    if label == "cusp13":
        spec = suite_specs("paper27")[13]
        if (spec.case, spec.configuration) != ("multipoles", "cusp"):
            raise RuntimeError(f"paper27[13] is {spec.name}, not the multipole cusp")
        mock = spec.build()
        return mock, np.asarray(mock.model)[None], f"{spec.name}, noiseless"
    raise ValueError(f"unknown mock label {label!r}")


# ------------------------------------------------------------------------ lenstronomy
def diag_sigma(f, v, rel=1e-6, floor=0.1):
    """``|d² f / dv_i²|^-1/2`` by central differences (f = -log L), steps ``rel max(|v_i|,
    floor)``; ``f(v)`` too."""
    f0 = f(v)
    sig = np.empty(v.size)
    for i in range(v.size):
        h = rel * max(abs(v[i]), floor)
        e = np.zeros(v.size)
        e[i] = h
        d2 = (f(v + e) - 2.0 * f0 + f(v - e)) / h**2
        sig[i] = 1.0 / np.sqrt(abs(d2)) if d2 != 0 else h * 1e3
    return sig, f0


def domain_bounds(n_img: int) -> tuple[np.ndarray, np.ndarray]:
    """jaxcab's parameter domain in lenstronomy's ``v``: n_sersic in [0.5, 8] (jaxcab's
    Sérsic), R_sersic and beta_shapelets > 0 (1e-4); the rest free."""
    lo, hi = np.full(7 * n_img + 7, -np.inf), np.full(7 * n_img + 7, np.inf)
    i = 7 * n_img
    lo[i], lo[i + 1], hi[i + 1], lo[i + 6] = 1e-4, 0.5, 8.0, 1e-4
    return lo, hi


def polish(f, v_start, sig, maxiter, bounds):
    """scipy L-BFGS-B on ``f(v_start + sig z)`` within ``bounds`` (lo, hi in ``v``); returns
    (v, f, iterations, message)."""
    from scipy.optimize import minimize

    lo, hi = bounds
    zb = list(zip((lo - v_start) / sig, (hi - v_start) / sig, strict=True))
    res = minimize(lambda z: f(v_start + sig * z), np.zeros(v_start.size), method="L-BFGS-B",
                   bounds=zb, options=dict(maxiter=maxiter, maxfun=100 * maxiter, eps=1e-4,
                                           ftol=1e-13, gtol=1e-7, maxcor=30))
    return v_start + sig * res.x, float(res.fun), int(res.nit), str(res.message)


def pso(f, v_start, sig, n_part, n_iter, seed, width=3.0):
    """lenstronomy's PSO on ``-f`` in the box v_start +- width sig, the start the global best."""
    from lenstronomy.Sampling.Samplers.pso import ParticleSwarmOptimizer

    np.random.seed(seed)

    def logl(z):
        return -f(v_start + sig * np.asarray(z))

    opt = ParticleSwarmOptimizer(logl, -width * np.ones(v_start.size),
                                 width * np.ones(v_start.size), n_part)
    zero = np.zeros(v_start.size)
    opt.set_global_best(zero, zero, logl(zero))
    best, _ = opt.optimize(max_iter=n_iter, verbose=False)
    return v_start + sig * np.asarray(best)


# ------------------------------------------------------------------------------ one mock
def run_mock(label: str, args) -> dict:
    t_all = time.perf_counter()
    mock, images, desc = build(label, args.seed)
    t_build = time.perf_counter() - t_all
    truth = np.asarray(mock.truth.log_flux_ratios)
    inp = fit_inputs(mock, images=images[0])
    problem, data = inp.problem, inp.data
    setup, p0 = cab_init(mock, "truth")

    def logl_jax(params) -> float:
        params = {k: jnp.asarray(v) for k, v in params.items()}
        try:
            built = setup.build(params)
        except ValueError as e:  # outside jaxcab's parameter domain
            print(f"[{label}] jaxcab cannot evaluate there: {e}", flush=True)
            return float("nan")
        return float(log_likelihood(problem, data, *built).log_likelihood)

    row = dict(mock=label, description=desc, p_min=float(mock.p_min),
               snr_arc=float(mock.snr_arc), n_pixels=problem.n_pixels,
               supersampling=int(mock.supersampling), build_s=t_build)
    row.update({f"F_true_{p}": truth[i] for i, p in enumerate(PAIRS)})
    print(f"[{label}] {desc}: P_min {mock.p_min:g}, SNR_arc {mock.snr_arc:.0f}, "
          f"{problem.n_pixels} pixels, supersampling {mock.supersampling} "
          f"(built in {t_build:.0f} s)", flush=True)

    # 1. jaxcab
    t0 = time.perf_counter()
    res = fit_cab(mock, images=images, max_steps=args.max_steps)
    t_jax = time.perf_counter() - t0
    b = int(res.best[0])
    p_jax = {k: np.asarray(v[0]) for k, v in res.params.items()}
    f_jax = np.asarray(res.per_realization[0])
    row.update(jax_s=t_jax, jax_compile_s=float(res.compile_s), jax_run_s=float(res.run_s),
               jax_steps=int(np.asarray(res.steps)[0, b]),
               jax_converged=bool(res.converged[0]), jax_loss=float(res.losses[0, b]),
               jax_loss_start=float(res.loss_start), jax_grad_norm=float(res.grad_norm[0]))
    print(f"[{label}] jaxcab: {t_jax:.0f} s ({row['jax_steps']} steps, converged "
          f"{row['jax_converged']}), loss {row['jax_loss']:.6g}, whitened |grad| "
          f"{row['jax_grad_norm']:.2g}, S {np.round(truth - f_jax, 3).tolist()}", flush=True)

    if args.from_jax_only:  # step 3 alone (rows of referee_from_jax.csv)
        lt = LenstronomyCAB(mock, problem, np.asarray(data.data), setup, p0,
                            ps_supersampling=args.ps_supersampling)
        bounds = domain_bounds(lt.n)
        v_jax = lt.v_from_params(p_jax)
        t0 = time.perf_counter()
        v_lj, f_lj, nit_lj, _ = polish(lambda v: -lt.log_likelihood(v), v_jax,
                                       diag_sigma(lambda v: -lt.log_likelihood(v), v_jax)[0],
                                       args.from_jax_iter, bounds)
        F_lj = lt.log_flux_ratios(v_lj)
        row.update(logL_jax_at_jax=logl_jax(p_jax), logL_len_at_jax=lt.log_likelihood(v_jax),
                   logL_len_polish_from_jax=-f_lj,
                   logL_jax_polish_from_jax=logl_jax(lt.params_from_v(v_lj)),
                   polish_from_jax_iter=nit_lj, polish_from_jax_s=time.perf_counter() - t0,
                   max_dF_polish_from_jax=float(np.max(np.abs(F_lj - f_jax))))
        row.update({f"S_lenjax_{p}": truth[i] - F_lj[i] for i, p in enumerate(PAIRS)})
        np.savez(Path(args.out) / f"referee_from_jax_{label}.npz", v_jax=v_jax,
                 v_len_from_jax=v_lj)
        print(f"[{label}] from jaxcab's optimum: logL jaxcab {row['logL_jax_at_jax']:.6g} -> "
              f"{row['logL_jax_polish_from_jax']:.6g}, lenstronomy {row['logL_len_at_jax']:.6g}"
              f" -> {-f_lj:.6g}, max |F - F_jax| {row['max_dF_polish_from_jax']:.3g}",
              flush=True)
        return row

    # 2. lenstronomy from the start
    lt = LenstronomyCAB(mock, problem, np.asarray(data.data), setup, p0,
                        ps_supersampling=args.ps_supersampling)

    bounds = domain_bounds(lt.n)

    def f(v):
        if np.any(v < bounds[0]) or np.any(v > bounds[1]):
            return 1e300  # outside jaxcab's domain (the PSO)
        return -lt.log_likelihood(v)

    t0 = time.perf_counter()
    v0 = lt.v0
    sig, f0 = diag_sigma(f, v0)
    n_part, n_iter = (int(x) for x in args.pso.split("x"))
    n0 = lt.n_calls
    v_pso = pso(f, v0, sig, n_part, n_iter, args.seed) if n_part > 0 else v0
    t_pso = time.perf_counter() - t0
    f_pso = f(v_pso)
    row.update(len_pso_s=t_pso, len_pso_calls=lt.n_calls - n0, logL_len_pso=-f_pso)
    print(f"[{label}] lenstronomy PSO {args.pso}: {t_pso:.0f} s, -logL start {f0:.6g} -> "
          f"{f_pso:.6g}", flush=True)
    t0 = time.perf_counter()
    n0 = lt.n_calls
    v_len, f_len, nit, msg = polish(f, v_pso, sig, args.polish_iter, bounds)
    t_pol = time.perf_counter() - t0
    f_len_F = lt.log_flux_ratios(v_len)
    row.update(len_polish_s=t_pol, len_polish_calls=lt.n_calls - n0, len_polish_iter=nit,
               len_polish_message=msg[:60])
    print(f"[{label}] lenstronomy L-BFGS-B: {t_pol:.0f} s, {nit} iterations "
          f"({row['len_polish_calls']} calls, '{msg[:40]}'), -logL {f_len:.6g}, "
          f"S {np.round(truth - f_len_F, 3).tolist()}", flush=True)

    # 3. lenstronomy polish from jaxcab's optimum
    v_jax = lt.v_from_params(p_jax)
    vectors = dict(v_start=v0, sigma_diag=sig, v_pso=v_pso, v_len=v_len, v_jax=v_jax)
    if args.from_jax_iter > 0:
        t0 = time.perf_counter()
        v_lj, f_lj, nit_lj, msg_lj = polish(f, v_jax, diag_sigma(f, v_jax)[0],
                                            args.from_jax_iter, bounds)
        F_lj = lt.log_flux_ratios(v_lj)
        vectors["v_len_from_jax"] = v_lj
        row.update(logL_len_polish_from_jax=-f_lj,
                   logL_jax_polish_from_jax=logl_jax(lt.params_from_v(v_lj)),
                   polish_from_jax_iter=nit_lj,
                   polish_from_jax_s=time.perf_counter() - t0,
                   max_dF_polish_from_jax=float(np.max(np.abs(F_lj - f_jax))))
        row.update({f"S_lenjax_{p}": truth[i] - F_lj[i] for i, p in enumerate(PAIRS)})
        print(f"[{label}] lenstronomy L-BFGS-B from jaxcab's optimum: {nit_lj} iterations, "
              f"-logL {f(v_jax):.6g} -> {f_lj:.6g} (jaxcab's -logL there "
              f"{-row['logL_jax_polish_from_jax']:.6g}), max |F - F_jax| "
              f"{row['max_dF_polish_from_jax']:.3g}", flush=True)

    # 4. both likelihoods at the start and both optima
    p_len = lt.params_from_v(v_len)
    row.update(logL_jax_at_start=logl_jax(p0), logL_len_at_start=-f0,
               logL_jax_at_jax=logl_jax(p_jax), logL_len_at_jax=lt.log_likelihood(v_jax),
               logL_jax_at_len=logl_jax(p_len), logL_len_at_len=-f_len)
    row["dlogL_codes_at_jax"] = row["logL_len_at_jax"] - row["logL_jax_at_jax"]
    row["dlogL_codes_at_len"] = row["logL_len_at_len"] - row["logL_jax_at_len"]
    row["jax_better_by_jax"] = row["logL_jax_at_jax"] - row["logL_jax_at_len"]
    row["jax_better_by_len"] = row["logL_len_at_jax"] - row["logL_len_at_len"]
    s_jax, s_len = truth - f_jax, truth - f_len_F
    row.update({f"S_jax_{p}": s_jax[i] for i, p in enumerate(PAIRS)})
    row.update({f"S_len_{p}": s_len[i] for i, p in enumerate(PAIRS)})
    row.update(maxS_jax=float(np.max(np.abs(s_jax))), maxS_len=float(np.max(np.abs(s_len))),
               max_dF_len_jax=float(np.max(np.abs(f_len_F - f_jax))),
               wall_s=time.perf_counter() - t_all)
    if args.out:
        np.savez(Path(args.out) / f"referee_{label}.npz", **vectors)
    print(f"[{label}] logL jaxcab/lenstronomy: start {row['logL_jax_at_start']:.6g} / "
          f"{row['logL_len_at_start']:.6g}; at jaxcab's optimum {row['logL_jax_at_jax']:.6g} / "
          f"{row['logL_len_at_jax']:.6g}; at lenstronomy's {row['logL_jax_at_len']:.6g} / "
          f"{row['logL_len_at_len']:.6g}; max|S| jax {row['maxS_jax']:.3f} len "
          f"{row['maxS_len']:.3f}; wall {row['wall_s']:.0f} s", flush=True)
    return row


# ---------------------------------------------------------------------------- outputs
def write_csv(path: Path, rows: list[dict]) -> None:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def read_csv(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            if v == "":
                r[k] = float("nan")
                continue
            try:
                r[k] = float(v)
            except (TypeError, ValueError):
                pass
    return rows


def write_md(path: Path, rows: list[dict], command: str) -> None:
    lines = [
        "# Referee: jaxcab's CAB fit vs lenstronomy's CAB fit of the same images",
        "",
        "Made by (one core, `taskset -c 1`):",
        "",
        f"    {command}",
        "",
        "S_ij = F_true - F_hat. logL: each code's log-likelihood (jaxcab's without the fit's",
        "prior / gauge terms). `jax` / `len` optimum: jaxcab's BFGS from the truth / lenstronomy's",
        "PSO + L-BFGS-B from the truth. `len from jax`: lenstronomy's L-BFGS-B started at",
        "jaxcab's optimum.",
        "",
        "| mock | SNR_arc | max\\|S\\| jax | max\\|S\\| len | max\\|F_len - F_jax\\| | "
        "logL_jax @jax | logL_len @jax | logL_jax @len | logL_len @len | "
        "jax's optimum better by: logL_jax / logL_len | codes' difference @jax / @len | "
        "polish from jax's optimum: gain in logL_len / logL_jax, max\\|ΔF\\| | "
        "wall s (jax / PSO / polish) |",
        "|" + "---|" * 12,
    ]
    nan = float("nan")
    for r in rows:
        gain_len = r.get("logL_len_polish_from_jax", nan) - r["logL_len_at_jax"]
        gain_jax = r.get("logL_jax_polish_from_jax", nan) - r["logL_jax_at_jax"]
        lines.append(
            f"| {r['mock']} | {r['snr_arc']:.0f} | {r['maxS_jax']:.3f} | {r['maxS_len']:.3f} | "
            f"{r['max_dF_len_jax']:.3f} | {r['logL_jax_at_jax']:.1f} | "
            f"{r['logL_len_at_jax']:.1f} | {r['logL_jax_at_len']:.1f} | "
            f"{r['logL_len_at_len']:.1f} | {r['jax_better_by_jax']:.2f} / "
            f"{r['jax_better_by_len']:.2f} | {r['dlogL_codes_at_jax']:.3g} / "
            f"{r['dlogL_codes_at_len']:.3g} | {gain_len:.3g} / {gain_jax:.3g}, "
            f"{r.get('max_dF_polish_from_jax', nan):.3g} | "
            f"{r['jax_s']:.0f} / {r['len_pso_s']:.0f} / {r['len_polish_s']:.0f} |")
    lines += ["", "S_ij per pair (jax / len):", "",
              "| mock | " + " | ".join(f"S{p}" for p in PAIRS) + " |", "|" + "---|" * 7]
    for r in rows:
        lines.append(f"| {r['mock']} | " + " | ".join(
            f"{r[f'S_jax_{p}']:+.3f} / {r[f'S_len_{p}']:+.3f}" for p in PAIRS) + " |")
    conclusion = path.with_name("referee_conclusion.md")
    if conclusion.exists():
        lines += ["", conclusion.read_text().strip()]
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mocks", default="hs0,cusp13,hs0_pmin5e4,hs1,hs2,hs3,hs4")
    ap.add_argument("--out", default="examples/results/sys_uncert")
    ap.add_argument("--max-steps", type=int, default=1000)
    ap.add_argument("--pso", default="40x60", help="particles x iterations (0x0: none)")
    ap.add_argument("--polish-iter", type=int, default=150)
    ap.add_argument("--from-jax-iter", type=int, default=60)
    ap.add_argument("--ps-supersampling", type=int, default=11)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--from-jax-only", action="store_true",
                    help="only jaxcab's fit and lenstronomy's polish from its optimum "
                         "(referee_from_jax.csv)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out / "referee.csv", out / "referee.md"
    if args.from_jax_only:
        csv_path = out / "referee_from_jax.csv"
    command = "PYTHONPATH=$PWD python examples/sys_uncert_referee.py " + " ".join(sys.argv[1:])
    rows = read_csv(csv_path)
    done = {r["mock"] for r in rows}
    for label in args.mocks.split(","):
        if label in done:
            print(f"[{label}] already in {csv_path}: skipped", flush=True)
            continue
        rows.append(run_mock(label, args))
        write_csv(csv_path, rows)
        if not args.from_jax_only:
            write_md(md_path, rows, command)
    if not args.from_jax_only:
        write_md(md_path, rows, command)
    print(f"wrote {csv_path} and {md_path}")


if __name__ == "__main__":
    main()
