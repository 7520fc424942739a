"""Is a new macromodel fit at least as good as the previous one, under the new fit's own
set-up? For each lens: the previous committed fit's parameters (``git show COMMIT:...``) and
the new fit's, both evaluated with the new fit's set-up (its sky column, cores, priors) on the
same data: -log L (imaging + the 5 mas image-position term), the set-up's prior penalty and
their sum (the fit's loss without its weak start prior, which depends on the start).
A previous optimum that scores lower than the new one would mean the new fit missed it.

Usage: ``python examples/results/real_quads/optimum_compare.py COMMIT [LENS[:EXTRA.npz] ...]
>> optimum_compare.txt`` (the new fits: ``examples/results/real_quads/LENS/macro.npz``;
``EXTRA.npz``: one more fit of that lens to score the same way).
"""

import subprocess
import sys
import tempfile
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import jaxcab  # noqa: F401  (float64)
from jaxcab.fit._inputs import fit_inputs
from jaxcab.fit.storage import load_result
from jaxcab.io.real_quads import SHARED_LENSES, find_real_quads, load_real_quad
from jaxcab.likelihood import log_likelihood
from jaxcab.likelihood.positions import ImagePositions

SIGMA_ASTRO = 0.005  # as examples/real_quads.py
RESULTS = Path("examples/results/real_quads")


def score(inp, setup, params) -> tuple[float, float]:
    """(-log L with the image-position term, the set-up's prior penalty)."""
    p = {k: jnp.asarray(v) for k, v in params.items()}
    res = log_likelihood(inp.problem, inp.data, *setup.build(p),
                         positions=ImagePositions(SIGMA_ASTRO))
    u = setup.space.to_unconstrained(p)
    return float(-res.log_likelihood), float(setup.penalty(u, u, p))


def committed_result(commit: str, path: Path):
    """:func:`load_result` of ``path`` as it was at ``commit`` (``git show``)."""
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / path.name
        copy.write_bytes(subprocess.run(["git", "show", f"{commit}:{path}"], check=True,
                                        capture_output=True).stdout)
        return load_result(copy)[0]


def main(argv: list[str]) -> None:
    commit, lenses = argv[0], argv[1:] or list(SHARED_LENSES)
    root = find_real_quads(Path(__file__).parents[2] / "real_quads.py")
    for entry in lenses:
        lens, _, extra = entry.partition(":")
        inp = fit_inputs(load_real_quad(root / lens).observation)
        new, _, _ = load_result(RESULTS / lens / "macro.npz")
        old = committed_result(commit, RESULTS / lens / "macro.npz")
        print(f"== {lens}: new fit's set-up: sky {new.model.sky}, sersic_core "
              f"{new.model.sersic_core:.4f}, satellite_core {new.model.satellite_core:.4f}")
        rows = [("new fit", new.params), (f"fit of {commit[:7]}", old.params)]
        if extra:
            rows.append((extra, load_result(extra)[0].params))
        for label, params in rows:
            nll, pen = score(inp, new.model, params)
            p = params
            print(f"  {label}: -log L {nll:9.2f}  prior {pen:7.2f}  sum {nll + pen:9.2f}"
                  f"   (theta_E {float(p['theta_E']):.4f}, gamma "
                  f"{float(p['t']) + 1.0:.3f}, gamma_ext "
                  f"{float(np.hypot(*np.asarray(p['gamma_ext']))):.3f})")


if __name__ == "__main__":
    main(sys.argv[1:])
