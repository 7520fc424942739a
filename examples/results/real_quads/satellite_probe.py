"""Why PSJ1606's macromodel does not converge: where the satellite's centre sits and which
parameters carry the gradient at the end of the fit.

For each ``macro.npz`` given: the satellite centre's distance from the nearest likelihood
sample (the data's pixel centres: the fit's supersampling is 1) and the largest entries of
the raw gradient of the loss (-log L of the cutouts + the set-up's priors; unconstrained
parameters, not whitened; the 5 mas image-position term left out).

With ``--split``: the gradient of -log L with respect to the satellite centre through its
SIS mass and through its Sérsic light separately, at the fit and 0.01" (a quarter pixel) off.

With ``--core``: the same split, and -log L along x through the fit's satellite centre
(+-0.02"), without a core and with the default core of both (``sample_core``,
``jaxcab.fit.setups``), and the gradient at the fit against central finite
differences (step 1e-6").

Usage: ``python examples/results/real_quads/satellite_probe.py [--split | --core] MACRO.npz
[...] >> satellite_probe.txt`` (the shared real_quads folder must be found).
"""

import dataclasses
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit._inputs import fit_inputs
from jaxcab.fit.setups import build_light, build_point_sources, sample_core
from jaxcab.fit.storage import load_result
from jaxcab.io.real_quads import find_real_quads, load_real_quad
from jaxcab.likelihood import log_likelihood

LENS = "PSJ1606-2333"


def entry_names(space, params) -> list[str]:
    out = []
    for n in space.names:
        k = int(np.size(params[n]))
        out += [f"{n}[{i}]" for i in range(k)] if k > 1 else [n]
    return out


def centre_loss(inp, m, p):
    """-log L as a function of the satellite centre of the mass and of the light."""

    def loss(c_mass, c_light):
        lens = m.lens({**p, "satellite_center": c_mass})
        light = build_light({**p, "satellite_center": c_light}, m)
        return -log_likelihood(inp.problem, inp.data, lens, light,
                               build_point_sources(p)).log_likelihood

    return loss


def split_gradient(inp, r) -> None:
    """d(-log L)/d(satellite centre) through the SIS mass and through the Sérsic light."""
    p = {k: jnp.asarray(v) for k, v in r.params.items()}
    grad = jax.jit(jax.grad(centre_loss(inp, r.model, p), argnums=(0, 1)))
    for label, shift in (("at the fit", 0.0), ("0.01 arcsec off in x", 0.01)):
        c = p["satellite_center"] + jnp.array([shift, 0.0])
        gm, gl = grad(c, c)
        print(f"  {label}: through the SIS mass {np.round(np.asarray(gm), 1).tolist()}, "
              f"through its Sérsic light {np.round(np.asarray(gl), 1).tolist()}")


def core_scan(inp, r) -> None:
    """-log L along x through the satellite centre, without and with the default core."""
    p = {k: jnp.asarray(v) for k, v in r.params.items()}
    c0 = p["satellite_center"]
    offsets = np.linspace(-0.02, 0.02, 21)
    core = sample_core(inp.problem)
    print(f"  -log L - its value at the fit's centre, along x (arcsec offsets "
          f"{offsets[0]:+.3f} .. {offsets[-1]:+.3f}, step {offsets[1] - offsets[0]:.3f}):")
    for c in (0.0, core):
        m = dataclasses.replace(r.model, satellite_core=c)
        f = jax.jit(lambda c_: centre_loss(inp, m, p)(c_, c_))  # noqa: B023
        v0 = float(f(c0))
        row = [float(f(c0 + jnp.array([d, 0.0]))) - v0 for d in offsets]
        print(f"    core {c:.4f}: " + " ".join(f"{v:+.1f}" for v in row))
        g = np.asarray(jax.jit(jax.grad(f))(c0))
        h = 1e-6
        fd = [(float(f(c0 + h * e)) - float(f(c0 - h * e))) / (2 * h) for e in jnp.eye(2)]
        print(f"      gradient at the fit's centre {np.round(g, 2).tolist()}, finite "
              f"differences {np.round(fd, 2).tolist()}")
    print(f"  split with the core {core:.4f}:")
    split_gradient(inp, dataclasses.replace(r, model=dataclasses.replace(
        r.model, satellite_core=core)))


def main(paths: list[str]) -> None:
    split, core = "--split" in paths, "--core" in paths
    paths = [p for p in paths if p not in ("--split", "--core")]
    q = load_real_quad(find_real_quads(Path(__file__).parents[2] / "real_quads.py") / LENS)
    inp = fit_inputs(q.observation)
    xs, ys = np.asarray(inp.problem.x).ravel(), np.asarray(inp.problem.y).ravel()
    for path in paths:
        r, _, _ = load_result(path)
        if split:
            print(f"== {path}: gradient with respect to the satellite centre")
            split_gradient(inp, r)
            continue
        if core:
            print(f"== {path}: the satellite's core (model core {r.model.satellite_core})")
            core_scan(inp, r)
            continue
        setup, space = r.model, r.model.space
        c = np.asarray(r.params["satellite_center"])
        u0 = space.to_unconstrained({k: jnp.asarray(v) for k, v in r.params.items()})

        def loss(u, setup=setup, space=space, u0=u0):
            p = space.to_constrained(u)
            res = log_likelihood(inp.problem, inp.data, *setup.build(p))
            return -res.log_likelihood + setup.penalty(u, u0, p)

        g = np.asarray(jax.jit(jax.grad(loss))(u0))
        names = entry_names(space, r.params)
        print(f"== {path}: sky {setup.sky}, loss {r.loss:.2f}, whitened |grad| "
              f"{r.grad_norm:.3g}")
        print(f"  satellite centre ({c[0]:.6f}, {c[1]:.6f}) arcsec; nearest likelihood "
              f"sample {np.hypot(xs - c[0], ys - c[1]).min():.2e} arcsec away "
              f"(pixel {q.observation.frame.pixel_scale:.4f} arcsec)")
        print(f"  raw |grad| {np.linalg.norm(g):.3g}; largest entries:")
        for i in np.argsort(-np.abs(g))[:5]:
            print(f"    {names[i]:24s} {g[i]: .3g}")


if __name__ == "__main__":
    main(sys.argv[1:])
