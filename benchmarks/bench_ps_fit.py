"""Compile and run time of the global search's point-source fit (``_ps_fit_batch`` of
:mod:`jaxcab.fit.global_search`): the current version vs the previous one, same process.

    .venv/bin/python benchmarks/bench_ps_fit.py [--n 64] [--max-steps 200] [--repeats 5]
        [--mocks 4]

``old``: a frozen copy of the version before issue 20 (optimistix LM with the default
``jac="fwd"``, residuals with the autodiff lens Jacobian ``jaxcab.lensing.jacobian``).
``new``: the module's (``jac="bwd"``: the Jacobian materialised by ``jax.jacrev``;
closed-form SIE + shear Hessian in the residuals); ``old+bwd``: the old one with
``jac="bwd"`` alone (the two changes' shares). Sizes: those of
``search_starts`` (``n_candidates`` = 64 starts, ``max_steps`` = 200). Compile time is
ahead of time (``jit(...).lower(...).compile()``), split into trace + lower and XLA compile;
run time is the median of ``repeats`` calls after a warm-up. Then both fit the starts of
:func:`~jaxcab.fit.global_search.point_source_candidates` on ``mocks`` SIE + shear quads
(exact image positions from :func:`jaxcab.solve.solve_lens_equation`) and the candidates'
parameters and position chi² are compared.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from _timing import median_time

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit import global_search as gs
from jaxcab.lensing import jacobian, ray_shoot
from jaxcab.mass.shear import Shear
from jaxcab.mass.sie import SIE
from jaxcab.solve import solve_lens_equation


def _residuals_old(v, args):
    x, y, sigma = args
    lens = gs._lens_from_v(v)
    bx, by = ray_shoot(lens, x, y)
    jac = jacobian(lens, x, y)
    dx, dy = jnp.mean(bx) - bx, jnp.mean(by) - by
    a, b, c, d = jac[:, 0, 0], jac[:, 0, 1], jac[:, 1, 0], jac[:, 1, 1]
    det = a * d - b * c
    ux = (d * dx - c * dy) / det / sigma
    uy = (-b * dx + a * dy) / det / sigma
    prior = jnp.concatenate([v[1:3] / gs.PS_PRIOR_E, v[5:7] / gs.PS_PRIOR_GAMMA])
    return jnp.concatenate([ux, uy, prior])


def _ps_fit_batch_old(v0, x, y, sigma, max_steps: int, options=None):
    solver = optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10)

    def one(v):
        sol = optx.least_squares(_residuals_old, solver, v, (x, y, sigma),
                                 max_steps=max_steps, options=options, throw=False)
        r = _residuals_old(sol.value, (x, y, sigma))
        chi2 = jnp.sum(r[:8] ** 2)
        return sol.value, jnp.where(jnp.isfinite(chi2), chi2, jnp.inf)

    return jax.vmap(one)(v0)


IMPLS = {"old": _ps_fit_batch_old,
         "old+bwd": lambda *a: _ps_fit_batch_old(*a, options=dict(jac="bwd")),
         "new": gs._ps_fit_batch.__wrapped__}


def quads(n: int, seed: int = 0):
    """``n`` (x, y) image sets (``(4,)`` each) of random SIE + shear lenses."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        lens = SIE(rng.uniform(1.0, 1.6), rng.uniform(0.5, 0.9), rng.uniform(0, np.pi),
                   rng.normal(0, 0.05), rng.normal(0, 0.05)) \
            + Shear(rng.uniform(0.0, 0.1), rng.uniform(0, np.pi))
        r, a = 0.08 * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
        im = solve_lens_equation(lens, r * np.cos(a), r * np.sin(a), search_radius=3.0,
                                 min_magnification=1e-2)
        if len(im) == 4:
            out.append((np.asarray(im.x), np.asarray(im.y)))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--max-steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--mocks", type=int, default=4)
    args = ap.parse_args()
    mocks = quads(args.mocks)
    x, y = (jnp.asarray(a) for a in mocks[0])
    sigma = jnp.asarray(0.004)
    v0 = jnp.asarray(np.random.default_rng(1).normal(0, 0.1, (args.n, 7))
                     + np.r_[np.log(1.3), 0, 0, 0, 0, 0, 0])
    compiled, times = {}, {}
    for name, impl in IMPLS.items():
        fn = jax.jit(lambda v, x, y, s, impl=impl: impl(v, x, y, s, args.max_steps))
        t0 = time.perf_counter()
        low = fn.lower(v0, x, y, sigma)
        t1 = time.perf_counter()
        compiled[name] = low.compile()
        t2 = time.perf_counter()
        run = median_time(lambda c=compiled[name]: c(v0, x, y, sigma), args.repeats)
        times[name] = (t1 - t0, t2 - t1, run)
        print(f"{name}: trace+lower {t1 - t0:.2f} s, XLA compile {t2 - t1:.2f} s, run "
              f"{1e3 * run:.1f} ms  (n = {args.n}, max_steps = {args.max_steps})", flush=True)
    lo_o, c_o, r_o = times["old"]
    for name in ("old+bwd", "new"):
        lo_n, c_n, r_n = times[name]
        print(f"ratio old/{name}: trace+lower {lo_o / lo_n:.1f}x, compile {c_o / c_n:.1f}x, "
              f"total {(lo_o + c_o) / (lo_n + c_n):.1f}x, run {r_o / r_n:.2f}x")

    # the same optimum: the candidates of point_source_candidates on each mock
    worst_v, worst_chi2, n_diff = 0.0, 0.0, 0
    for k, (xm, ym) in enumerate(mocks):
        got = {}
        for name in ("old", "new"):
            saved = gs._ps_fit_batch
            gs._ps_fit_batch = lambda *a, c=compiled[name]: c(*a[:4])
            try:
                got[name] = gs.point_source_candidates(xm, ym, n_candidates=args.n,
                                                       max_steps=args.max_steps)
            finally:
                gs._ps_fit_batch = saved
        o, n = got["old"], got["new"]
        ok = np.isfinite(o.chi2) & np.isfinite(n.chi2)
        n_diff += int(np.sum(np.isfinite(o.chi2) != np.isfinite(n.chi2)))
        f_o, f_n = o.features()[ok], n.features()[ok]
        dv = float(np.max(np.abs(f_o - f_n))) if ok.any() else 0.0
        dchi2 = float(np.max(np.abs(o.chi2[ok] - n.chi2[ok]))) if ok.any() else 0.0
        worst_v, worst_chi2 = max(worst_v, dv), max(worst_chi2, dchi2)
        # what search_starts keeps: the distinct candidates, by chi2
        u_o, u_n = gs._unique(o, 0.02, 16), gs._unique(n, 0.02, 16)
        same_u = u_o.size == u_n.size and bool(
            np.max(np.abs(o.features()[u_o] - n.features()[u_n]), initial=0.0) < 1e-5)
        print(f"mock {k}: {int(ok.sum())}/{args.n} finite in both, best chi2 old "
              f"{np.min(o.chi2):.3e} new {np.min(n.chi2):.3e}; max |d features| {dv:.2e}, "
              f"max |d chi2| {dchi2:.2e}, max |d theta_E| "
              f"{np.max(np.abs(o.theta_E[ok] - n.theta_E[ok])):.2e}; distinct candidates "
              f"(search_starts' _unique) {u_o.size} / {u_n.size}, the same lenses: {same_u}")
    print(f"all mocks: max |d features| {worst_v:.2e}, max |d chi2| {worst_chi2:.2e}, "
          f"candidates finite in one only: {n_diff}")


if __name__ == "__main__":
    main()
