"""Deflection + Hessian of EPL + shear + elliptical multipoles (m = 1, 3, 4) on 10^6 points.

jaxcab (jit, autodiff Hessian) and lenstronomy 1.14.2 (EPL + SHEAR + 3 x MULTIPOLE_ELL at phi = 0,
its analytic Hessians) in the same run; compile time separate; medians of repeats; ratio printed.

    python benchmarks/bench_macro_lens.py [--n 1000000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import time

import equinox as eqx
import jax
import numpy as np

import jaxcab  # noqa: F401  (float64)
from jaxcab.lensing import hessian
from jaxcab.mass.epl import EPL
from jaxcab.mass.multipoles import EllipticalMultipole
from jaxcab.mass.shear import Shear

THETA_E, T, Q, GAMMA, PHI_EXT = 1.5, 1.05, 0.75, 0.06, -0.5
MULTIPOLES = ((1, 0.004, 0.3), (3, 0.005, 0.1), (4, 0.015, 0.0))


def jaxcab_lens():
    lens = EPL(theta_E=THETA_E, t=T, q=Q, phi=0.0) + Shear(gamma=GAMMA, phi=PHI_EXT)
    for m, a, phi_m in MULTIPOLES:
        lens = lens + EllipticalMultipole(m=m, a_m=a, phi_m=phi_m, q=Q, phi=0.0, theta_E=THETA_E)
    return lens


def lenstronomy_model():
    from lenstronomy.LensModel.lens_model import LensModel
    from lenstronomy.Util.param_util import phi_q2_ellipticity, shear_polar2cartesian

    e1, e2 = phi_q2_ellipticity(0.0, Q)
    g1, g2 = shear_polar2cartesian(PHI_EXT, GAMMA)
    kwargs = [
        {"theta_E": THETA_E, "gamma": T + 1, "e1": e1, "e2": e2, "center_x": 0.0, "center_y": 0.0},
        {"gamma1": g1, "gamma2": g2, "ra_0": 0.0, "dec_0": 0.0},
    ]
    for m, a, phi_m in MULTIPOLES:
        kwargs.append({"m": m, "a_m": a * THETA_E, "phi_m": phi_m, "q": Q, "center_x": 0.0,
                       "center_y": 0.0, "r_E": THETA_E})
    return LensModel(["EPL", "SHEAR"] + ["MULTIPOLE_ELL"] * 3), kwargs


@eqx.filter_jit
def deflection_and_hessian(lens, x, y):
    return lens.deflection(x, y), hessian(lens, x, y)


def timed(fn, repeat):
    """(median wall s, median process-CPU s, last output): on a shared machine the CPU time
    of this process is the steadier number."""
    times, cpus = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return float(np.median(times)), float(np.median(cpus)), out


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    x = rng.uniform(-3, 3, args.n)
    y = rng.uniform(-3, 3, args.n)
    lens = jaxcab_lens()
    xj, yj = jax.numpy.asarray(x), jax.numpy.asarray(y)

    t0 = time.perf_counter()
    jax.block_until_ready(deflection_and_hessian(lens, xj, yj))
    t_compile = time.perf_counter() - t0
    t_jax, c_jax, ((ax, ay), hj) = timed(lambda: deflection_and_hessian(lens, xj, yj), args.repeat)

    model, kwargs = lenstronomy_model()

    def lt():
        return model.alpha(x, y, kwargs), model.hessian(x, y, kwargs)

    t_lt, c_lt, ((lax_, lay), hl) = timed(lt, args.repeat)
    err_a = np.max(np.abs(np.asarray(ax) - lax_)) / np.max(np.abs(lax_))
    err_h = max(np.max(np.abs(np.asarray(a) - b)) for a, b in zip(hj, hl, strict=True))
    print(f"EPL + shear + multipoles (m=1,3,4), deflection + Hessian on {args.n:,} points, "
          f"{os.cpu_count()} CPU cores, device {jax.devices()[0].platform}")
    print(f"  jaxcab      : {t_jax:8.3f} s wall, {c_jax:8.3f} s CPU   (first call incl. compile "
          f"{t_compile:.2f} s)")
    print(f"  lenstronomy : {t_lt:8.3f} s wall, {c_lt:8.3f} s CPU")
    print(f"  ratio lenstronomy / jaxcab = {t_lt / t_jax:.2f}x wall, {c_lt / c_jax:.2f}x CPU "
          f"(load average {os.getloadavg()[0]:.1f})")
    print(f"  agreement: max |d alpha| / max|alpha| = {err_a:.1e}, max |d H| = {err_h:.1e}")


if __name__ == "__main__":
    main()
