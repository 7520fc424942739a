"""The cutout likelihood at supersampling s, value and value+grad, for several ray-shooting
block sizes of the design matrix (``jaxcab.likelihood.design.BLOCK_POINTS``), same run.

    .venv/bin/python benchmarks/bench_design_blocks.py [--s 3] [--lens cab|epl_shear]
        [--blocks 4096,16384,100000000]

Set-up of ``bench_likelihood.py`` (200 x 200 frame, four 40 x 40 cutouts, Sérsic + n_max 5
shapelets, 4 point sources); ``--lens cab``: four CurvedArcSIE (PerCutout), ``epl_shear``: the
EPL + shear shared by the cutouts. The blocks are those of the ray shooting
(``ray_shoot_cutouts``); a block size above the sub-pixels of a cutout is one block a cutout.
Prints median times (ms), compile seconds, log L.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time
from pathlib import Path

import equinox as eqx
import jax

import jaxcab.likelihood.design as design
from jaxcab.light.shapelets import Shapelets
from jaxcab.likelihood import PerCutout, log_likelihood, make_data, make_problem
from jaxcab.likelihood.simulate import simulate_image


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--s", type=int, default=3)
    p.add_argument("--lens", choices=("cab", "epl_shear"), default="cab")
    p.add_argument("--blocks", default="4096,16384,100000000")
    a = p.parse_args()
    path = Path(__file__).with_name("bench_likelihood.py")
    spec = importlib.util.spec_from_file_location("bench_likelihood", path)
    bl = importlib.util.module_from_spec(spec)
    sys.modules["bench_likelihood"] = bl
    spec.loader.exec_module(bl)
    lens, src_true, ps_true, frame, psf, noise, cutouts, cab, _ = bl.setup()
    key = jax.random.key(1)
    sim = simulate_image(lens, src_true, ps_true, frame, psf, noise, key=key, supersampling=a.s)
    problem = make_problem(frame, cutouts, psf, a.s)
    data = make_data(problem, sim.data, noise)
    shp = src_true[1]
    src = src_true[0] + Shapelets(5, shp.beta, shp.center_x, shp.center_y)
    params = (PerCutout(cab) if a.lens == "cab" else lens, src, ps_true)
    print(f"{a.lens}, s = {a.s}, load {os.getloadavg()}")
    for bp in (int(v) for v in a.blocks.split(",")):
        design.BLOCK_POINTS = bp

        def f(p, bp=bp):  # a new function per block size: a new trace
            return log_likelihood(problem, data, *p).log_likelihood

        for name, fn in (
            ("value", eqx.filter_jit(f)),
            ("value+grad", eqx.filter_jit(eqx.filter_value_and_grad(f))),
        ):
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(params))
            c = time.perf_counter() - t0
            t = bl.median_time(lambda fn=fn: jax.block_until_ready(fn(params)), 3, repeat=3)
            val = float(out if name == "value" else out[0])
            print(f"  BLOCK_POINTS {bp:>9d} {name:<10s} {1e3 * t:8.1f} ms  (compile {c:5.1f} s)"
                  f"  log L {val:.9f}")  # fmt: skip
    print(f"load at the end {os.getloadavg()}")


if __name__ == "__main__":
    main()
