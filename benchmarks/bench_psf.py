"""Binning + Gaussian PSF of four 40x40 cutouts (+ margin): separable matrices vs lenstronomy.

    .venv/bin/python benchmarks/bench_psf.py

For supersampling s in {1, 3}: the surface brightness of four cutouts is given on their
margin-extended supersampled grids ((40 + 2m) s)²; jaxcab applies ``K_y @ S @ K_x.T`` to
the stack (jitted, matrices built once, and also rebuilt inside the call as when sigma is
fitted); lenstronomy's ``Numerics.re_size_convolve`` (PSF 'GAUSSIAN', ``ndimage``) does the same
regions one by one. Prints the median time per call of the four cutouts and the ratio.
"""

from __future__ import annotations

import timeit

import equinox as eqx
import jax
import numpy as np
from lenstronomy.Data.pixel_grid import PixelGrid as LPixelGrid
from lenstronomy.Data.psf import PSF
from lenstronomy.ImSim.Numerics.numerics import Numerics

import jaxcab  # noqa: F401
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.psf import GaussianPSF, blur_operator, required_margin

N_CUT, SIZE, PIX, SIGMA = 4, 40, 0.05, 0.08


def best_time(fn, number, repeat=7):
    return np.median(timeit.repeat(fn, number=number, repeat=repeat)) / number


def bench(s: int, rng) -> None:
    psf = GaussianPSF(SIGMA)
    m = required_margin(psf, PIX, s)
    n_in = SIZE + 2 * m
    cut = PixelGrid(SIZE, SIZE, PIX)
    sb = rng.random((N_CUT, n_in * s, n_in * s))
    sb_j = jax.device_put(sb)

    blur = blur_operator(psf, cut, s, m)
    apply = eqx.filter_jit(lambda b, x: b(x))
    rebuild = eqx.filter_jit(lambda p, x: blur_operator(p, cut, s, m)(x))
    apply(blur, sb_j).block_until_ready()
    rebuild(psf, sb_j).block_until_ready()
    t_apply = best_time(lambda: apply(blur, sb_j).block_until_ready(), 200)
    t_rebuild = best_time(lambda: rebuild(psf, sb_j).block_until_ready(), 200)

    region = LPixelGrid(
        n_in, n_in, np.diag([PIX, PIX]), -0.5 * (n_in - 1) * PIX, -0.5 * (n_in - 1) * PIX
    )
    psf_l = PSF(psf_type="GAUSSIAN", fwhm=SIGMA * 2 * np.sqrt(2 * np.log(2)))
    numerics = Numerics(region, psf_l, supersampling_factor=s)
    # lenstronomy's 1-d flux order for its supersampled grid (row-major over sub-pixels)
    flat = [x.ravel() for x in sb]

    def lenstronomy_call():
        return [numerics.re_size_convolve(f) for f in flat]

    t_len = best_time(lenstronomy_call, 50)
    ours = np.asarray(apply(blur, sb_j))
    ref = np.stack(lenstronomy_call())[:, m : m + SIZE, m : m + SIZE]
    # lenstronomy pads with edge values; with a margin >= kernel radius the cropped
    # interior is the same linear map
    diff = np.max(np.abs(ours - ref)) / np.max(np.abs(ref))
    print(
        f"s={s}: margin {m} px, input {N_CUT}x{n_in * s}x{n_in * s}: "
        f"jaxcab {t_apply * 1e6:8.1f} us (matrices rebuilt: {t_rebuild * 1e6:8.1f} us), "
        f"lenstronomy {t_len * 1e6:8.1f} us, ratio lenstronomy/jaxcab "
        f"{t_len / t_apply:6.1f} ({t_len / t_rebuild:6.1f}); max rel. diff {diff:.1e}"
    )


def main():
    rng = np.random.default_rng(0)
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}")
    print(f'{N_CUT} cutouts of {SIZE}x{SIZE} pixels, sigma_PSF = {SIGMA}", pixel {PIX}"')
    for s in (1, 3):
        bench(s, rng)


if __name__ == "__main__":
    main()
