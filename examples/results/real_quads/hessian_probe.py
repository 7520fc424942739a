"""Is a negative Hessian eigenvalue at a macromodel fit a saddle, or an artefact of the
certificate's finite differences? At a fit's parameters: the Hessian of its loss (-log L with
the 5 mas image-position term + the set-up's prior; the weak start prior centred on the point,
1e-2 on the diagonal) by autodiff (one Hessian-vector product per coordinate) and by central
differences of the gradient at two steps, all in Jacobi-scaled unconstrained coordinates
(z_i = sqrt|H_ii| u_i, so that eigenvalues compare across parameters); the smallest
eigenvalues of each, and along the autodiff Hessian's most negative direction the loss itself
at +-0.01, 0.1, 1 (a saddle falls on both sides, noise does not).

Usage: ``python examples/results/real_quads/hessian_probe.py LENS[:FIT.npz] ... >>
hessian_probe.txt`` (default fit ``examples/results/real_quads/LENS/macro.npz``).
"""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit._inputs import fit_inputs
from jaxcab.fit.optimise import fd_hessian_of, loss_function
from jaxcab.fit.storage import load_result
from jaxcab.io.real_quads import find_real_quads, load_real_quad
from jaxcab.likelihood.positions import ImagePositions

SIGMA_ASTRO = 0.005  # as examples/real_quads.py
RESULTS = Path("examples/results/real_quads")


def probe(lens: str, path: Path, root: Path) -> None:
    inp = fit_inputs(load_real_quad(root / lens).observation)
    fit = load_result(path)[0]
    setup = fit.model
    u0 = setup.space.to_unconstrained({k: jnp.asarray(v) for k, v in fit.params.items()})
    obj = loss_function(setup, inp.problem, positions=ImagePositions(SIGMA_ASTRO), u_ref=u0)
    loss = jax.jit(lambda u: obj(u, inp.data))
    grad = jax.jit(jax.grad(lambda u: obj(u, inp.data)))
    hvp = jax.jit(lambda u, v: jax.jvp(grad, (u,), (v,))[1])
    n = u0.size
    eye = np.eye(n)
    h_ad = np.array([np.asarray(hvp(u0, jnp.asarray(e))) for e in eye])
    h_ad = 0.5 * (h_ad + h_ad.T)
    scale = 1.0 / np.sqrt(np.maximum(np.abs(np.diag(h_ad)), 1e-12))
    s = np.diag(scale)
    print(f"== {lens}: {path}  n = {n}, loss {float(loss(u0)):.4f}, |g| (scaled) "
          f"{np.linalg.norm(scale * np.asarray(grad(u0))):.2e}")
    w_ad, v_ad = np.linalg.eigh(s @ h_ad @ s)
    print(f"  autodiff Hessian, scaled: smallest eigenvalues "
          f"{np.array2string(w_ad[:4], precision=3)}, largest {w_ad[-1]:.3g}")
    for step in (1e-4, 1e-3):
        h_fd = fd_hessian_of(lambda z: scale * np.asarray(grad(u0 + scale * z)), np.zeros(n),
                             step)
        w_fd = np.linalg.eigvalsh(h_fd)
        rel = np.linalg.norm(h_fd - s @ h_ad @ s) / np.linalg.norm(s @ h_ad @ s)
        print(f"  central differences, step {step:g} (scaled units): smallest "
              f"{np.array2string(w_fd[:4], precision=3)}; |H_fd - H_ad| / |H_ad| {rel:.1e}")
    d = scale * v_ad[:, 0]
    f0 = float(loss(u0))
    line = {t: float(loss(u0 + t * d)) - f0 for t in (-1.0, -0.1, -0.01, 0.01, 0.1, 1.0)}
    print("  loss - loss(fit) along the most negative autodiff direction (scaled units): "
          + ", ".join(f"{t:+g}: {v:+.4g}" for t, v in line.items()))
    names = [f"{k}[{i}]" for k, size in zip(setup.space.names, setup.space.sizes, strict=True)
             for i in range(size)]
    top = np.argsort(-np.abs(v_ad[:, 0]))[:5]
    print("  that direction's largest components: "
          + ", ".join(f"{names[i]} {v_ad[i, 0]:+.2f}" for i in top))


def main(argv: list[str]) -> None:
    root = find_real_quads(Path(__file__).parents[2] / "real_quads.py")
    for entry in argv:
        lens, _, extra = entry.partition(":")
        probe(lens, Path(extra) if extra else RESULTS / lens / "macro.npz", root)


if __name__ == "__main__":
    main(sys.argv[1:])
