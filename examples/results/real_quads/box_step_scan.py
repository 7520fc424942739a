"""The PSF-variance box step (README here): chi² of J1251's macromodel as image 0's position
moves along x, with lenstronomy's rule (the amplitude box follows the model's position) and
with jaxcab's fit rule (the box fixed at the observed position).

    python examples/results/real_quads/box_step_scan.py \
        > examples/results/real_quads/box_step_scan.txt
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxcab
from jaxcab.fit.storage import load_result
from jaxcab.io.real_quads import find_real_quads, load_real_quad
from jaxcab.likelihood import log_likelihood
from jaxcab.likelihood.imaging import psf_variance_amplitudes
from jaxcab.likelihood.problem import make_problem

macro, _, _ = load_result("examples/results/real_quads/J1251+2935/macro.npz")
q = load_real_quad(find_real_quads(Path(__file__).parents[2] / "real_quads.py") / "J1251+2935")
obs = q.observation
inp = jaxcab.fit.fit_inputs(obs)
free = make_problem(obs.frame, obs.cutouts, obs.psf, obs.supersampling,
                    pad_to=inp.problem.shape[1:])
p0 = {k: jnp.asarray(v) for k, v in macro.params.items()}


@jax.jit
def scan(dx):
    p = dict(p0)
    p["ps_x"] = p0["ps_x"].at[0].add(dx)
    built = macro.model.build(p)
    out = []
    for problem in (free, inp.problem):
        r = log_likelihood(problem, inp.data, *built)
        out += [r.chi2, psf_variance_amplitudes(problem, inp.data.data, built[2])[0]]
    return out


print("# dx (arcsec) | lenstronomy rule: chi2, A_0 | fixed box (jaxcab fits): chi2, A_0")
for dx in np.linspace(-0.03, 0.03, 31):
    c1, a1, c2, a2 = (float(v) for v in scan(dx))
    print(f"{dx:+.4f} | {c1:.3f} {a1:.4f} | {c2:.3f} {a2:.4f}")
