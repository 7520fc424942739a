"""CAB cutout likelihood: jaxcab value and value+grad vs lenstronomy's value, same set-up.

    .venv/bin/python benchmarks/bench_likelihood.py [--quick]

Set-up (paper §3.2): a 200 x 200 frame at 0.05"/pix, Gaussian PSF sigma = 0.08", HST-like
noise; an EPL + shear quad, four 40 x 40 cutouts around the images; the fit model is one
``CurvedArcSIE`` (+ shift alpha0) per cutout, a shared Sérsic + n_max = 5 shapelet source and
four point sources: 1 + 21 + 4 = 26 linear amplitudes, solved by weighted least squares.

For supersampling s in {1, 3}:

- jaxcab: ``log_likelihood`` (jitted) value, and value + gradient w.r.t. every field of the
  lenses, the source and the point sources; single data set, and 30 noise realisations
  (a) one parameter set, batched data (design matrix shared, solves vmapped) and (b) one
  parameter set per realisation, vmapped (what 30 parallel fits evaluate). Compile times apart.
- lenstronomy 1.14.2, value only: per cutout an ``ImageLinearFit`` on the cutout grown by the
  PSF margin (``CURVED_ARC_TAN_DIFF`` + ``SHIFT`` lens, ``SERSIC_ELLIPSE`` + ``SHAPELETS``
  source, ``LENSED_POSITION`` point sources, likelihood mask = the cutout), its
  ``linear_response_matrix`` and ``error_response``; the four are concatenated and solved
  jointly by ``de_lens.get_param_WLS`` and scored with the model-based variance, as
  ``ImageLinearFit.likelihood_data_given_model`` does for one frame. lenstronomy cannot
  share one source between per-cutout lenses in one model; this is its honest equivalent.
  30 realisations cost 30 single values there (no batching).

Prints median wall times (ms), the ratios, the machine load, and the two likelihood values
(they differ slightly: lenstronomy's point sources are an interpolated, supersampled PSF,
ours the exact pixel integral).
"""

from __future__ import annotations

import os
import sys
import time
import timeit

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from lenstronomy.Data.imaging_data import ImageData
from lenstronomy.Data.psf import PSF
from lenstronomy.ImSim import de_lens
from lenstronomy.ImSim.image_linear_solve import ImageLinearFit
from lenstronomy.LensModel.lens_model import LensModel
from lenstronomy.LightModel.light_model import LightModel
from lenstronomy.PointSource.point_source import PointSource
from lenstronomy.Util import param_util

import jaxcab  # noqa: F401  (float64)
from jaxcab.imaging.cutouts import make_cutouts
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel
from jaxcab.imaging.psf import GaussianPSF
from jaxcab.lensing import cab_from_lens
from jaxcab.light.point_source import PointSources
from jaxcab.light.sersic import Sersic
from jaxcab.light.shapelets import Shapelets
from jaxcab.likelihood import CutoutData, PerCutout, log_likelihood, make_data, make_problem
from jaxcab.likelihood.simulate import simulate_image
from jaxcab.mass.epl import EPL
from jaxcab.mass.shear import Shear
from jaxcab.solve import solve_lens_equation

N_PIX, PIX, SIGMA_PSF, SIZE, N_REAL = 200, 0.05, 0.08, 40, 30
FWHM = 2.0 * np.sqrt(2.0 * np.log(2.0))


def median_time(fn, number, repeat=5):
    return np.median(timeit.repeat(fn, number=number, repeat=repeat)) / number


def block(x):
    return jax.block_until_ready(x)


def setup():
    lens = EPL(1.5, 1.0, 0.75, 0.4) + Shear(0.06, 1.0)
    bx, by = 0.03, -0.02
    im = solve_lens_equation(lens, bx, by, min_magnification=0.5)
    assert len(im) == 4, im
    rng = np.random.default_rng(7)
    src_true = Sersic(30.0, 0.2, 2.0, 0.7, 0.3, bx, by, b_n="approx") + Shapelets(
        5, 0.12, bx, by, 3.0 * rng.normal(size=21)
    )
    ps_true = PointSources(im.x, im.y, 3.0 * np.abs(im.magnification))
    frame = PixelGrid(N_PIX, N_PIX, PIX)
    psf, noise = GaussianPSF(SIGMA_PSF), NoiseModel()
    cutouts = make_cutouts(frame, im.x, im.y, size=SIZE)
    assert all(c.ny == SIZE for c in cutouts), cutouts
    cab = cab_from_lens(lens, im.x, im.y)  # fields of shape (4,)
    return lens, src_true, ps_true, frame, psf, noise, cutouts, cab, im


def lenstronomy_value(s, frame, psf, noise, cutouts, cab, src, ps, data_frame, margin):
    """A closure computing the lenstronomy value of the joint four-cutout likelihood."""
    n_in = SIZE + 2 * margin
    fits, kw_lens = [], []
    sersic, shp = src[0], src[1]
    e1, e2 = param_util.phi_q2_ellipticity(float(sersic.phi), float(sersic.q))
    kw_source = [
        dict(
            amp=1.0,
            R_sersic=float(sersic.R_sersic),
            n_sersic=float(sersic.n_sersic),
            e1=e1,
            e2=e2,
            center_x=float(sersic.center_x),
            center_y=float(sersic.center_y),
        ),
        dict(
            n_max=5,
            beta=float(shp.beta),
            center_x=float(shp.center_x),
            center_y=float(shp.center_y),
            amp=np.ones(21),
        ),
    ]
    kw_ps = [dict(ra_image=np.asarray(ps.x), dec_image=np.asarray(ps.y), point_amp=np.ones(4))]
    data_frame = np.asarray(data_frame)
    for k, c in enumerate(cutouts):
        r0, c0 = c.row0 - margin, c.col0 - margin
        region = frame.window(r0, c0, n_in, n_in)
        x00, y00 = region.pixel_to_arcsec(0, 0)
        kw_data = dict(
            image_data=data_frame[r0 : r0 + n_in, c0 : c0 + n_in],
            background_rms=float(noise.sigma_bkg),
            exposure_time=float(noise.t_exp),
            ra_at_xy_0=float(x00),
            dec_at_xy_0=float(y00),
            transform_pix2angle=np.diag([PIX, PIX]),
        )
        mask = np.zeros((n_in, n_in))
        mask[margin:-margin, margin:-margin] = 1
        fits.append(
            ImageLinearFit(
                ImageData(**kw_data),
                PSF(psf_type="GAUSSIAN", fwhm=SIGMA_PSF * FWHM),
                lens_model_class=LensModel(["CURVED_ARC_TAN_DIFF", "SHIFT"]),
                source_model_class=LightModel(["SERSIC_ELLIPSE", "SHAPELETS"]),
                point_source_class=PointSource(
                    ["LENSED_POSITION"], fixed_magnification_list=[False]
                ),
                kwargs_numerics=dict(supersampling_factor=s, point_source_supersampling_factor=11),
                likelihood_mask=mask,
            )
        )
        sg = np.sign(float(cab.s_tan[k]))
        kw_lens.append(
            [
                dict(
                    tangential_stretch=float(cab.lambda_tan[k]),
                    radial_stretch=float(cab.lambda_rad[k]),
                    curvature=abs(float(cab.s_tan[k])),
                    direction=float(cab.phi_tan[k]) - sg * np.pi / 2,
                    dtan_dtan=sg * float(cab.dtan_lambda_tan[k]) / float(cab.lambda_tan[k]),
                    center_x=float(cab.x0[k]),
                    center_y=float(cab.y0[k]),
                ),
                dict(alpha_x=float(cab.alpha0_x[k]), alpha_y=float(cab.alpha0_y[k])),
            ]
        )
    bkg2, t_exp = float(noise.sigma_bkg) ** 2, float(noise.t_exp)

    def value():
        a_list, d_list, c_list = [], [], []
        for fit, kl in zip(fits, kw_lens, strict=True):
            a_list.append(fit.linear_response_matrix(kl, kw_source, None, kw_ps))
            d_list.append(fit.data_response)
            c_list.append(fit.error_response(kl, kw_ps, None)[0])
        a, d, c_d = np.hstack(a_list), np.concatenate(d_list), np.concatenate(c_list)
        _, _, model = de_lens.get_param_WLS(a.T, 1.0 / c_d, d, inv_bool=False)
        c_model = bkg2 + np.maximum(model, 0.0) / t_exp
        return -0.5 * np.sum((model - d) ** 2 / c_model)

    return value


def run(s, quick):
    lens, src_true, ps_true, frame, psf, noise, cutouts, cab, im = setup()
    sim = simulate_image(
        lens,
        src_true,
        ps_true,
        frame,
        psf,
        noise,
        key=jax.random.key(1),
        supersampling=s,
        n_realizations=N_REAL,
    )
    problem = make_problem(frame, cutouts, psf, s)
    data_all = make_data(problem, sim.data, noise)
    data_one = make_data(problem, sim.data[0], noise)
    shp = src_true[1]
    src_fit = src_true[0] + Shapelets(5, shp.beta, shp.center_x, shp.center_y)  # to be solved
    params = (PerCutout(cab), src_fit, ps_true)

    def loglike(p, data):
        return log_likelihood(problem, data, *p).log_likelihood

    value = eqx.filter_jit(loglike)
    value_grad = eqx.filter_jit(eqx.filter_value_and_grad(loglike))
    vmap_vg = eqx.filter_jit(eqx.filter_vmap(eqx.filter_value_and_grad(loglike)))
    vmap_value = eqx.filter_jit(eqx.filter_vmap(loglike))
    batch_params = jax.tree.map(
        lambda v: jnp.broadcast_to(v, (N_REAL, *v.shape)), eqx.filter(params, eqx.is_array)
    )
    batch_params = eqx.combine(batch_params, eqx.filter(params, eqx.is_array, inverse=True))
    # one CutoutData per realisation, stacked on a leading axis (noise model included)
    batch_data = CutoutData(
        data_all.data,
        data_all.solve_variance,
        NoiseModel(jnp.full(N_REAL, noise.sigma_bkg), jnp.full(N_REAL, noise.t_exp)),
    )

    rows = []

    def bench(name, fn, number):
        t0 = time.perf_counter()
        block(fn())
        compile_s = time.perf_counter() - t0
        t = median_time(lambda: block(fn()), number, repeat=3 if quick else 5)
        rows.append((name, t, compile_s))
        return t

    n1 = 3 if quick else 10
    t_val = bench("jaxcab value", lambda: value(params, data_one), n1)
    t_vg = bench("jaxcab value+grad", lambda: value_grad(params, data_one), n1)
    t_b = bench(
        f"jaxcab value, {N_REAL} realisations (data batch)", lambda: value(params, data_all), 2
    )
    t_bv = bench(
        f"jaxcab value, {N_REAL} (params, data) vmapped",
        lambda: vmap_value(batch_params, batch_data),
        1,
    )
    t_bvg = bench(
        f"jaxcab value+grad, {N_REAL} (params, data) vmapped",
        lambda: vmap_vg(batch_params, batch_data),
        1,
    )

    margin = problem.margin
    lt = lenstronomy_value(
        s, frame, psf, noise, cutouts, cab, params[1], ps_true, sim.data[0], margin
    )
    t0 = time.perf_counter()
    v_lt = lt()
    lt_first = time.perf_counter() - t0
    t_lt = median_time(lt, 2 if quick else 5, repeat=3 if quick else 5)
    rows.append(("lenstronomy value", t_lt, lt_first))
    v_jx = float(value(params, data_one))

    print(
        f"\n=== supersampling {s}: 4 cutouts {SIZE}x{SIZE}, 26 linear amplitudes, "
        f"margin {margin} px ==="
    )
    for name, t, c in rows:
        print(f"  {name:<52s} {1e3 * t:9.2f} ms   (first call {c:6.2f} s)")
    print(f"  ratio lenstronomy value / jaxcab value        : {t_lt / t_val:7.1f}")
    print(f"  ratio lenstronomy value / jaxcab value+grad   : {t_lt / t_vg:7.1f}")
    print(
        f"  ratio {N_REAL} x lenstronomy value / jaxcab batched value (data batch): "
        f"{N_REAL * t_lt / t_b:7.1f}"
    )
    print(
        f"  ratio {N_REAL} x lenstronomy value / jaxcab vmapped value+grad       : "
        f"{N_REAL * t_lt / t_bvg:7.1f}"
    )
    print(
        f"  per realisation, vmapped value+grad: {1e3 * t_bvg / N_REAL:.2f} ms; "
        f"vmapped value: {1e3 * t_bv / N_REAL:.2f} ms"
    )
    print(
        f"  log L: jaxcab {v_jx:.6f}, lenstronomy {v_lt:.6f} "
        f"(rel. diff {abs(v_jx - v_lt) / abs(v_lt):.1e})"
    )


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    print(
        f"jax {jax.__version__}, devices {jax.devices()}, cpus {os.cpu_count()}, "
        f"load average {os.getloadavg()}"
    )
    for s in (1, 3):
        run(s, quick)
    print(f"\nload average at the end {os.getloadavg()}")
