"""The peers' problem: a full-frame chi² of an EPL + shear lens and a Sérsic source, jaxcab vs
lenstronomy (and herculens when installed), same run, one thread each recommended.

    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \\
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_peers.py [--n-pix 200] [--n-vmap 30]
        [--supersampling 1] [--repeats 5]

Set-up: an ``n_pix x n_pix`` frame at 0.05"/pix, a 17 x 17 pixelated Gaussian PSF (sigma
0.08"), EPL (theta_E 1.2", gamma 2.1) + shear, elliptical Sérsic source, float64; the model
image with given amplitudes and its chi² against one noisy image (jaxcab:
:func:`jaxcab.likelihood.frame_model` + :func:`~jaxcab.likelihood.frame_log_likelihood`;
lenstronomy 1.14.2: ``ImageModel.image`` + ``ImageData.log_likelihood``).

Cells (median wall time; compile = first call of the jitted function): forward, value_and_grad
(w.r.t. every lens and source field), and ``n_vmap`` parameter sets vmapped, forward and
value_and_grad. lenstronomy has no gradient and no batching: its cells are the forward value
and ``n_vmap`` forward values in a loop. herculens (optional benchmark dependency, not
installed in the project venv) is reported as skipped when it cannot be imported.
"""

from __future__ import annotations

import argparse
import os
import time

import equinox as eqx
import jax
import numpy as np
from _timing import median_time
from lenstronomy.Data.imaging_data import ImageData
from lenstronomy.Data.psf import PSF
from lenstronomy.ImSim.image_model import ImageModel
from lenstronomy.LensModel.lens_model import LensModel
from lenstronomy.LightModel.light_model import LightModel
from lenstronomy.Util import param_util
from lenstronomy.Util import simulation_util as sim_util

import jaxcab  # noqa: F401  (float64)
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel, add_noise
from jaxcab.imaging.pixel_psf import PixelPSF
from jaxcab.io.lenstronomy import lens_to_lenstronomy
from jaxcab.light.sersic import Sersic
from jaxcab.likelihood import frame_log_likelihood, frame_model
from jaxcab.mass.epl import EPL
from jaxcab.mass.shear import Shear

PIX, SIGMA, K = 0.05, 0.08, 17


def kernel():
    r = (np.arange(K) - K // 2) * PIX
    g = np.exp(-0.5 * (r[:, None] ** 2 + r[None, :] ** 2) / SIGMA**2)
    return g / g.sum()


def models():
    lens = EPL.from_ellipticity(1.2, 1.1, 0.08, -0.05) + Shear.from_components(0.03, -0.02)
    source = Sersic(20.0, 0.2, 1.5, 0.8, 0.4, 0.05, -0.03)
    return lens, source


def first_call(fn):
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    return time.perf_counter() - t0


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-pix", type=int, default=200)
    p.add_argument("--n-vmap", type=int, default=30)
    p.add_argument("--supersampling", type=int, default=1)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    frame = PixelGrid(a.n_pix, a.n_pix, PIX)
    psf, noise, s = PixelPSF(kernel()), NoiseModel(), a.supersampling
    lens, source = models()
    data = add_noise(jax.random.key(0), frame_model(lens, source, None, frame, psf), noise)

    def loss(params):
        model = frame_model(*params, None, frame, psf, supersampling=s)
        return frame_log_likelihood(data, model, noise)

    params = (lens, source)
    rng = np.random.default_rng(1)

    def jitter(v):
        return v * (1.0 + 1e-3 * rng.normal(size=(a.n_vmap, *np.shape(v))))

    batch = jax.tree.map(jitter, params)
    cells = {
        "forward": eqx.filter_jit(loss),
        "value_and_grad": eqx.filter_jit(eqx.filter_value_and_grad(loss)),
        f"vmap{a.n_vmap} forward": eqx.filter_jit(eqx.filter_vmap(loss)),
        f"vmap{a.n_vmap} value_and_grad": eqx.filter_jit(
            eqx.filter_vmap(eqx.filter_value_and_grad(loss))
        ),
    }
    print(
        f"jax {jax.__version__}, {a.n_pix}x{a.n_pix} frame, {K}x{K} PSF, supersampling {s}, "
        f"cpus {os.cpu_count()}, load {os.getloadavg()}"
    )
    jx = {}
    for name, fn in cells.items():
        arg = batch if name.startswith("vmap") else params
        c = first_call(lambda fn=fn, arg=arg: fn(arg))
        jx[name] = median_time(lambda fn=fn, arg=arg: fn(arg), a.repeats)
        print(f"  jaxcab {name:<22s} {1e3 * jx[name]:9.1f} ms   (compile {c:5.1f} s)")

    lens_list, kw_lens = lens_to_lenstronomy(lens)
    # written out: jaxcab's exact-b_n Sérsic has no exact lenstronomy counterpart (the
    # converter refuses it); SERSIC_ELLIPSE's approximate b_n is what a lenstronomy user runs
    se1, se2 = param_util.phi_q2_ellipticity(float(source.phi), float(source.q))
    sersic = dict(amp=20.0, R_sersic=0.2, n_sersic=1.5, center_x=0.05, center_y=-0.03)
    kw_src = [dict(sersic, e1=se1, e2=se2)]
    t_exp, bkg = float(noise.t_exp), float(noise.sigma_bkg)
    kw_data = sim_util.data_configure_simple(a.n_pix, PIX, t_exp, bkg)
    kw_data["image_data"] = np.asarray(data)  # the same pixel grid as PixelGrid (tests)
    im_data = ImageData(**kw_data)
    im = ImageModel(
        im_data,
        PSF(psf_type="PIXEL", kernel_point_source=kernel()),
        lens_model_class=LensModel(lens_list),
        source_model_class=LightModel(["SERSIC_ELLIPSE"]),
        kwargs_numerics=dict(supersampling_factor=s),
    )
    mask = np.ones(frame.shape)

    def lt_value():
        return im_data.log_likelihood(im.image(kw_lens, kw_src), mask)

    lt = median_time(lt_value, a.repeats)
    print(f"  lenstronomy forward            {1e3 * lt:9.1f} ms")
    print(f"  log L: jaxcab {float(cells['forward'](params)):.4f}, lenstronomy {lt_value():.4f}")
    print("  ratios jaxcab / lenstronomy (lower is faster):")
    print(f"    forward {jx['forward'] / lt:.2f}, value_and_grad {jx['value_and_grad'] / lt:.2f}")
    n = a.n_vmap
    print(
        f"    vmap{n} forward {jx[f'vmap{n} forward'] / (n * lt):.2f}, "
        f"vmap{n} value_and_grad {jx[f'vmap{n} value_and_grad'] / (n * lt):.2f} "
        f"(vs {n} lenstronomy forward values)"
    )
    try:
        import herculens  # noqa: F401
    except ImportError:
        print("  herculens: not installed (optional benchmark dependency), skipped")
    else:
        print("  herculens: installed, but its cells are not written yet")


if __name__ == "__main__":
    main()
