"""Where the time of one CAB loss value_and_grad goes (full-size quad), piece by piece.

    .venv/bin/python benchmarks/profile_cab_loss.py [--supersampling 3] [--repeat 5]
        [--cutout-size 40] [--mock PATH]

Pieces, each jitted on its own, timed as the median of ``--repeat`` calls after a warm-up
(compile excluded), forward and forward+reverse (value_and_grad of a random projection):

- ray shooting of the supersampled, margin-extended cutout grids through the four
  CurvedArcSIE (``ray_shoot_cutouts``);
- source basis (Sérsic + n_max = 5 shapelets) at fixed ray-shot coordinates;
- binning + separable PSF blur of the basis stack;
- the weighted linear solve and chi² (``_solve_one``) on fixed columns;
- the whole loss of :mod:`jaxcab.fit.optimise` (value, value_and_grad).

The mock is built once and cached (``--mock``, npz via ``Mock.save``); the 2-core VM is
shared, so the load average is printed with the numbers.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit._init import cab_init
from jaxcab.fit._inputs import _problem_and_data
from jaxcab.fit.optimise import Objective
from jaxcab.likelihood import CutoutData
from jaxcab.likelihood.design import design_matrix, ray_shoot_cutouts
from jaxcab.likelihood.imaging import _solve_one
from jaxcab.mocks import Mock, make_mock


def timed(fn, *args, repeat=5):
    """(wall, process CPU) seconds, medians over ``repeat`` calls after one warm-up. On the
    shared VM the CPU time of this process is the steadier number (wall includes waiting)."""
    jax.block_until_ready(fn(*args))
    walls, cpus = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        jax.block_until_ready(fn(*args))
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus)


def weights(tree, key):
    """Random weights shaped like a pytree of arrays (a generic cotangent)."""
    leaves = jax.tree.leaves(tree)
    keys = jax.random.split(key, len(leaves))
    return [jax.random.normal(k, jnp.shape(v)) for k, v in zip(keys, leaves, strict=True)]


def project(ws, tree):
    return sum(jnp.sum(w * v) for w, v in zip(ws, jax.tree.leaves(tree), strict=True))


def load_mock(path: str | None, supersampling: int, cutout_size: int) -> Mock:
    if path and Path(path).exists():
        return Mock.load(path)
    mock = make_mock("baseline", "cross", 700.0, seed=0, supersampling=supersampling,
                     cutout_size=cutout_size)
    if path:
        mock.save(path)
    return mock


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--supersampling", type=int, default=3)
    ap.add_argument("--cutout-size", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--mock", default=None, help="npz cache of the mock (Mock.save/load)")
    args = ap.parse_args()
    print(f"jax {jax.__version__}, cpus {os.cpu_count()}, load {os.getloadavg()}")
    mock = load_mock(args.mock, args.supersampling, args.cutout_size)
    mock_, problem, data = _problem_and_data(mock)
    model, params0 = cab_init(mock_, "truth")
    u = model.space.to_unconstrained(params0)
    print(f"sub-pixel grid {problem.x.shape} ({problem.x.size} points), data {problem.shape}, "
          f"{u.size} parameters")
    key = jax.random.PRNGKey(1)
    rows = []
    r = args.repeat

    def build(u_):
        return model.build(model.space.to_constrained(u_))

    # every array is an argument (closed-over arrays become constants XLA tries to fold)
    @eqx.filter_jit
    def ray(u_, prob):
        return ray_shoot_cutouts(build(u_)[0], prob.x, prob.y)

    @eqx.filter_jit
    def ray_vg(u_, prob, ws):
        return jax.value_and_grad(lambda v: project(ws, ray(v, prob)))(u_)

    bx, by = ray(u, problem)
    rows.append(("ray shooting (4 CurvedArcSIE)", timed(ray, u, problem, repeat=r),
                 timed(ray_vg, u, problem, weights((bx, by), key), repeat=r)))

    @eqx.filter_jit
    def basis(u_, bx_, by_):
        return build(u_)[1].basis(bx_, by_)

    @eqx.filter_jit
    def basis_vg(u_, bx_, by_, ws):
        return jax.value_and_grad(lambda *a: project(ws, basis(*a)), argnums=(0, 1, 2))(
            u_, bx_, by_)

    b = basis(u, bx, by)
    rows.append((f"source basis {b.shape}", timed(basis, u, bx, by, repeat=r),
                 timed(basis_vg, u, bx, by, weights(b, key), repeat=r)))

    @eqx.filter_jit
    def blur(prob, b_):
        return prob.apply_blur(b_)

    @eqx.filter_jit
    def blur_vg(prob, b_, ws):
        return jax.value_and_grad(lambda v: project(ws, prob.apply_blur(v)))(b_)

    cols = blur(problem, b)
    rows.append(("bin + blur", timed(blur, problem, b, repeat=r),
                 timed(blur_vg, problem, b, weights(cols, key), repeat=r)))

    @eqx.filter_jit
    def design(u_, prob):
        return design_matrix(prob, *build(u_))

    @eqx.filter_jit
    def design_vg(u_, prob, ws):
        return jax.value_and_grad(lambda v: project(ws, design(v, prob)))(u_)

    a = design(u, problem)
    rows.append((f"design matrix {a.shape}", timed(design, u, problem, repeat=r),
                 timed(design_vg, u, problem, weights(a, key), repeat=r)))

    n_lin = a.shape[0]
    opts = dict(ridge=1e-12, degenerate_tol=1e-20)

    @eqx.filter_jit
    def solve(a_, prob, dat):
        return _solve_one(a_.reshape(n_lin, -1), prob.mask.ravel(), dat.noise, prob.shape,
                          dat.data, dat.solve_variance, None, opts, False)[0]

    solve_vg = eqx.filter_jit(jax.value_and_grad(solve))
    rows.append(("linear solve + chi2", timed(solve, a, problem, data, repeat=r),
                 timed(solve_vg, a, problem, data, repeat=r)))

    @eqx.filter_jit
    def loss(u_, prob, dat):
        return Objective(model, prob, None, u)(
            u_, CutoutData(dat.data, dat.solve_variance, dat.noise, None))

    loss_vg = eqx.filter_jit(jax.value_and_grad(loss))
    rows.append(("whole loss", timed(loss, u, problem, data, repeat=r),
                 timed(loss_vg, u, problem, data, repeat=r)))

    print(f"\n{'piece':34s} {'value ms (cpu)':>18s} {'value+grad ms (cpu)':>22s}")
    for name, (w_f, c_f), (w_g, c_g) in rows:
        print(f"{name:34s} {1e3 * w_f:8.1f} ({1e3 * c_f:7.1f}) "
              f"{1e3 * w_g:10.1f} ({1e3 * c_g:8.1f})")
    print(f"load at the end {os.getloadavg()}")


if __name__ == "__main__":
    main()
