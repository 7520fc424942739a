"""EPL deflection + Hessian on many points: jaxcab vs lenstronomy 1.14.2, same run.

    .venv/bin/python benchmarks/bench_epl.py [--n 1000000] [--repeats 3]

jaxcab: one jitted function (the lens is an argument) returning the deflection and the autodiff
Hessian (``jaxcab.lensing.hessian``); trace + compile time is reported separately (ahead of
time, ``jit(...).lower(...).compile()``), then the median of ``repeats`` calls after a warm-up.
lenstronomy: ``LensModel(['EPL']).alpha`` + ``.hessian`` on the same points
(median of ``repeats``). Also reports the deflection alone and the reverse-mode gradient
of a scalar of the deflection w.r.t. all six parameters.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
from _timing import median_time
from lenstronomy.LensModel.lens_model import LensModel
from lenstronomy.Util.param_util import phi_q2_ellipticity

import jaxcab  # noqa: F401  (float64)
from jaxcab.lensing import hessian
from jaxcab.mass.epl import EPL, N_TERMS

PARAMS = dict(theta_E=1.2, t=1.1, q=0.6, phi=0.4, center_x=0.02, center_y=-0.03)


def deflection_and_hessian(lens, x, y):
    return lens.deflection(x, y), hessian(lens, x, y)


def deflection(lens, x, y):
    return lens.deflection(x, y)


def grad_params(lens, x, y):
    def loss(lens):
        ax, ay = lens.deflection(x, y)
        return jnp.sum(ax**2 + ay**2)

    return jax.grad(loss)(lens)


def _compile(fn, *args):
    """(compiled, seconds to trace + compile), compile kept apart from the timed runs."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - t0


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    x_np, y_np = rng.uniform(-3.0, 3.0, (2, args.n))
    x, y = jnp.asarray(x_np), jnp.asarray(y_np)
    lens = EPL(**PARAMS)

    print(
        f"EPL on {args.n:,} points, {N_TERMS} series terms; jax {jax.__version__} on "
        f"{jax.devices()[0].platform}, {os.cpu_count()} CPU cores visible"
    )

    results = {}
    for label, fn in [
        ("deflection+Hessian", deflection_and_hessian),
        ("deflection only   ", deflection),
        ("grad wrt 6 params ", grad_params),
    ]:
        compiled, t_compile = _compile(fn, lens, x, y)
        results[label] = median_time(lambda compiled=compiled: compiled(lens, x, y), args.repeats)
        print(f"jaxcab  {label}: compile {t_compile:.2f} s, median {results[label] * 1e3:.0f} ms")
    run, run_d = results["deflection+Hessian"], results["deflection only   "]

    lm = LensModel(["EPL"])
    e1, e2 = phi_q2_ellipticity(PARAMS["phi"], PARAMS["q"])
    kw = [
        dict(
            theta_E=PARAMS["theta_E"],
            gamma=PARAMS["t"] + 1.0,
            e1=e1,
            e2=e2,
            center_x=PARAMS["center_x"],
            center_y=PARAMS["center_y"],
        )
    ]
    l_run = median_time(lambda: (lm.alpha(x_np, y_np, kw), lm.hessian(x_np, y_np, kw)),
                        args.repeats)
    l_run_d = median_time(lambda: lm.alpha(x_np, y_np, kw), args.repeats)
    print(
        f"lenstronomy deflection+Hessian: median {l_run * 1e3:.0f} ms; "
        f"deflection only: median {l_run_d * 1e3:.0f} ms"
    )

    ax, ay = jax.jit(deflection)(lens, x, y)
    la = np.stack(lm.alpha(x_np, y_np, kw))
    err = np.max(np.hypot(np.asarray(ax) - la[0], np.asarray(ay) - la[1]) / np.hypot(*la))
    print(f"max relative deflection difference vs lenstronomy: {err:.1e}")
    print(
        f"speed-up (lenstronomy / jaxcab), deflection+Hessian: {l_run / run:.1f}x; "
        f"deflection only: {l_run_d / run_d:.1f}x"
    )


if __name__ == "__main__":
    main()
