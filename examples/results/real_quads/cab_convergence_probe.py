"""Why do most CAB realisations of J1251 stop with a large gradient? Four suspects, tested on
the ``cab.npz`` of the lenses (converged vs unconverged realisations):

1. the kink of the bilinear point-source stamp at pixel centres (the PSFs here are not
   supersampled): the distance of each fitted image from a pixel centre;
2. the whitening: the singular values of the fit's whitening matrix T (a huge one would
   inflate the whitened gradient of a benign point);
3. the CAB's extrapolated critical curve inside a cutout: the fraction of each cutout's
   likelihood pixels where det A has the other sign than at most pixels;
4. a Sérsic centre locked onto a likelihood sample, where its cusp (n > 1) has a diverging
   gradient: the distance of the lens light's centre from the nearest sub-pixel centre, and
   of the source's centre from the nearest traced ray (the sub-pixel centres mapped to the
   source plane through each cutout's CAB lens).

Usage: ``python examples/results/real_quads/cab_convergence_probe.py [DIR [LENS ...]] >
cab_convergence_probe.txt`` (reads ``DIR/LENS/cab.npz``, default DIR
``examples/results/real_quads`` and the three lenses below, and the shared real_quads folder).
"""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit._inputs import fit_inputs
from jaxcab.fit.checks import sample_distances
from jaxcab.fit.storage import load_result
from jaxcab.io.real_quads import find_real_quads, load_real_quad
from jaxcab.lensing import magnification

LENSES = ("J1251+2935", "J0405-3308", "J0259-1635")


def pixel_offsets(frame, x, y) -> np.ndarray:
    """Signed distance (pixels) of each position from the nearest pixel centre, (N, 4, 2)."""
    u, v = frame.to_aligned(np.asarray(x), np.asarray(y))
    j = (np.asarray(u) - float(frame.u[0])) / frame.pixel_scale
    i = (np.asarray(v) - float(frame.v[0])) / frame.pixel_scale
    return np.stack([j - np.round(j), i - np.round(i)], axis=-1)


def cutout_lenses(result, k: int) -> list:
    """The CAB lens of each cutout for realisation ``k``."""
    p = {name: jnp.asarray(v[k]) for name, v in result.params.items()}
    lens = result.model.lens(p).lens
    return [jax.tree_util.tree_map(
        lambda a, c=c: a[c] if getattr(a, "ndim", 0) >= 1 and a.shape[0] == 4 else a, lens)
        for c in range(result.model.n_images)]


def sersic_centre_distances(problem, result, k: int) -> tuple[float, float]:
    """(lens light's centre to the nearest sub-pixel centre, source centre to the nearest
    traced ray), arcsec (nan without lens light)."""
    d = sample_distances(result.model, problem, {n: v[k] for n, v in result.params.items()})
    return d.lens_light, d.source


def past_critical(problem, result, k: int) -> list[float]:
    """Per cutout: the fraction of likelihood pixels whose magnification has the minority
    sign (the CAB's critical curve crosses the cutout where it is > 0)."""
    s = problem.supersampling
    out = []
    for c, lc in enumerate(cutout_lenses(result, k)):
        mu = np.asarray(magnification(lc, problem.x[c][::s, ::s], problem.y[c][::s, ::s]))
        m = np.asarray(problem.mask[c])
        mu = mu[: m.shape[0], : m.shape[1]][m]
        out.append(float(np.mean(np.sign(mu) != np.sign(np.median(mu)))))
    return out


def main(argv: list[str]) -> None:
    root = find_real_quads(Path(__file__).parents[2] / "real_quads.py")
    base = Path(argv[0]) if argv else Path("examples/results/real_quads")
    for lens in argv[1:] or LENSES:
        q = load_real_quad(root / lens)
        problem = fit_inputs(q.observation).problem
        r, _, _ = load_result(base / lens / "cab.npz")
        ok = np.asarray(r.converged)
        off = np.abs(pixel_offsets(q.observation.frame, r.params["ps_x"], r.params["ps_y"]))
        nearest = off.min(axis=(1, 2))  # per realisation: the image closest to a node
        sv = np.linalg.svd(np.asarray(r.whiten[0]), compute_uv=False)
        crit = np.array([past_critical(problem, r, k) for k in range(ok.size)])
        dist = np.array([sersic_centre_distances(problem, r, k) for k in range(ok.size)])
        print(f"== {base / lens}: {int(ok.sum())}/{ok.size} converged; whitened |grad| median "
              f"{np.median(np.asarray(r.grad_norm)[~ok]) if (~ok).any() else float('nan'):.2g}"
              " (unconverged)")
        for name, sel in (("converged", ok), ("unconverged", ~ok)):
            if not sel.any():
                continue
            print(f"  {name:11s}: min distance of an image from a pixel centre (px) "
                  f"median {np.median(nearest[sel]):.3f}, min {nearest[sel].min():.3f}; "
                  f"cutout pixels past the CAB critical curve, mean per image "
                  f"{np.round(crit[sel].mean(axis=0), 3).tolist()}")
            print(f"  {'':11s}  Sérsic centre to the nearest sample (arcsec, median / min): "
                  f"lens light {np.median(dist[sel, 0]):.2g} / {np.min(dist[sel, 0]):.2g}, "
                  f"source to a traced ray {np.median(dist[sel, 1]):.2g} / "
                  f"{np.min(dist[sel, 1]):.2g}")
        print(f"  whitening T: singular values {sv.min():.2g} .. {sv.max():.2g}")


if __name__ == "__main__":
    main(sys.argv[1:])
